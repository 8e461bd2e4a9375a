//! `--record-seeds`: which seeds of a run are recorded, written as seeds and ranges such as
//! `0,1,5` or `0-3,7`. Ranges are inclusive, as a user reads them.

use std::collections::BTreeSet;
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
