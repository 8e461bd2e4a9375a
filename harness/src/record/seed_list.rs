//! `--record-seeds`: which seeds of a run are recorded, written as seeds and ranges such as
//! `0,1,5` or `0-3,7`. Ranges are inclusive, as a user reads them.

use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;

use thiserror::Error;

use crate::streams::Seed;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedList(BTreeSet<u32>);

#[derive(Debug, Error, PartialEq, Eq)]
#[error("{given:?} is not a seed list: {problem}; write e.g. 0,1,5 or 0-3")]
pub struct SeedListError {
    given: String,
    problem: String,
}

impl SeedList {
    pub fn contains(&self, seed: Seed) -> bool {
        self.0.contains(&seed.0)
    }

    /// The seeds, in increasing order.
    pub fn iter(&self) -> impl Iterator<Item = u32> + '_ {
        self.0.iter().copied()
    }
}

/// As it is written on the command line, runs of consecutive seeds as ranges: `0-3,7`.
impl fmt::Display for SeedList {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut runs: Vec<(u32, u32)> = Vec::new();
        for seed in self.iter() {
            match runs.last_mut() {
                Some((_, last)) if *last + 1 == seed => *last = seed,
                _ => runs.push((seed, seed)),
            }
        }
        let written: Vec<String> = runs
            .iter()
            .map(|&(first, last)| match first == last {
                true => first.to_string(),
                false => format!("{first}-{last}"),
            })
            .collect();
        f.write_str(&written.join(","))
    }
}

impl FromStr for SeedList {
    type Err = SeedListError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let error = |problem: String| SeedListError {
            given: text.to_owned(),
            problem,
        };
        let number = |part: &str| {
            part.trim()
                .parse::<u32>()
                .map_err(|_| error(format!("{:?} is not a whole number ≥ 0", part.trim())))
        };
        let mut seeds = BTreeSet::new();
        for item in text.split(',') {
            match item.split_once('-') {
                Some((first, last)) => {
                    let (first, last) = (number(first)?, number(last)?);
                    if first > last {
                        return Err(error(format!("the range {first}-{last} is empty")));
                    }
                    seeds.extend(first..=last);
                }
                None => {
                    seeds.insert(number(item)?);
                }
            }
        }
        Ok(Self(seeds))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seeds(text: &str) -> Vec<u32> {
        text.parse::<SeedList>().unwrap().0.into_iter().collect()
    }

    #[test]
    fn seed_lists_take_single_seeds_and_inclusive_ranges() {
        assert_eq!(seeds("0,1,5"), [0, 1, 5]);
        assert_eq!(seeds("0-3"), [0, 1, 2, 3]);
        assert_eq!(seeds("7, 2-3,2"), [2, 3, 7]);
    }

    #[test]
    fn seed_lists_are_written_back_with_ranges() {
        for (text, written) in [("0,1,5", "0-1,5"), ("7, 2-3,2", "2-3,7"), ("4", "4")] {
            assert_eq!(text.parse::<SeedList>().unwrap().to_string(), written);
        }
    }

    #[test]
    fn malformed_seed_lists_are_rejected_with_the_reason() {
        for (text, problem) in [
            ("", "\"\" is not a whole number"),
            ("1,,2", "\"\" is not a whole number"),
            ("-1", "\"\" is not a whole number"),
            ("3-1", "the range 3-1 is empty"),
            ("a", "\"a\" is not a whole number"),
        ] {
            let message = text.parse::<SeedList>().unwrap_err().to_string();
            assert!(message.contains(problem), "{text:?}: {message}");
        }
    }
}
