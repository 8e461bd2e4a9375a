//! Shards: a fixed split of a command's (cell, seed) units among `N` processes that may run at
//! once, on one machine or as the tasks of a Slurm array, each writing only its own per-seed
//! files. Every shard computes the same split from the same cells, so no shard needs to hear from
//! another: units are taken in order of decreasing expected cost and each goes to the shard with
//! the least expected work so far (the longest-processing-time rule), ties to the lower index.
//! The expected cost of a seed is measured (`costs.rs`, `harness/experiments/costs.toml`).

use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::costs::{self, CostTable};
use crate::experiment::Experiment;

/// Shard `index` of `count`, `1 ≤ index ≤ count`; written `index/count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

#[derive(Debug, Error, PartialEq)]
pub enum ShardError {
    #[error("--shard: {0:?} is not I/N with 1 ≤ I ≤ N, e.g. 3/8")]
    Syntax(String),
    #[error(
        "{variable}: {value:?} is not a whole number; inside a Slurm array, SLURM_ARRAY_TASK_ID, \
         SLURM_ARRAY_TASK_COUNT, SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_STEP give the shard"
    )]
    Slurm { variable: String, value: String },
    #[error(
        "SLURM_ARRAY_TASK_ID {id} is not one of the array's {count} task ids from {min} in steps \
         of {step}"
    )]
    SlurmRange {
        id: u32,
        count: u32,
        min: u32,
        step: u32,
    },
}

impl FromStr for Shard {
    type Err = ShardError;

    fn from_str(text: &str) -> Result<Self, ShardError> {
        let syntax = || ShardError::Syntax(text.to_owned());
        let (index, count) = text.split_once('/').ok_or_else(syntax)?;
        let (index, count) = (
            index.trim().parse().map_err(|_| syntax())?,
            count.trim().parse().map_err(|_| syntax())?,
        );
        if index == 0 || index > count {
            return Err(syntax());
        }
        Ok(Self { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// The shard of this Slurm array task, from `lookup` of the environment: task
    /// `SLURM_ARRAY_TASK_ID` of an array of `SLURM_ARRAY_TASK_COUNT` tasks numbered from
    /// `SLURM_ARRAY_TASK_MIN` in steps of `SLURM_ARRAY_TASK_STEP` (1 when unset) is shard
    /// `(id − min) / step + 1` of `count`. `None` outside an array job.
    pub fn from_slurm(lookup: impl Fn(&str) -> Option<String>) -> Result<Option<Self>, ShardError> {
        let Some(id) = lookup("SLURM_ARRAY_TASK_ID") else {
            return Ok(None);
        };
        let number = |variable: &str, value: Option<String>, default: u32| match value {
            None => Ok(default),
            Some(value) => value.trim().parse().map_err(|_| ShardError::Slurm {
                variable: variable.to_owned(),
                value,
            }),
        };
        let id = number("SLURM_ARRAY_TASK_ID", Some(id), 0)?;
        let count = number(
            "SLURM_ARRAY_TASK_COUNT",
            lookup("SLURM_ARRAY_TASK_COUNT"),
            0,
        )?;
        let min = number("SLURM_ARRAY_TASK_MIN", lookup("SLURM_ARRAY_TASK_MIN"), 0)?;
        let step = number("SLURM_ARRAY_TASK_STEP", lookup("SLURM_ARRAY_TASK_STEP"), 1)?;
        let out_of_range = ShardError::SlurmRange {
            id,
            count,
            min,
            step,
        };
        if step == 0 || id < min || (id - min) % step != 0 || (id - min) / step >= count {
            return Err(out_of_range);
        }
        Ok(Some(Self {
            index: (id - min) / step + 1,
            count,
        }))
    }

    /// For each experiment, the seeds of `0..seeds` that are this shard's, by the split of
    /// every (experiment, seed) unit described in the module's documentation.
    pub fn seeds_of(&self, experiments: &[&Experiment]) -> Vec<BTreeSet<u32>> {
        split(self.count, experiments, &expected_cost)
            .into_iter()
            .map(|shards| {
                (0u32..)
                    .zip(shards)
                    .filter(|&(_, shard)| shard == self.index)
                    .map(|(seed, _)| seed)
                    .collect()
            })
            .collect()
    }
}

/// The shard (1 to `count`) of every seed of every experiment, by the longest-processing-time
/// rule with `cost` of each of an experiment's seeds.
pub fn split(
    count: u32,
    experiments: &[&Experiment],
    cost: &dyn Fn(&Experiment) -> u64,
) -> Vec<Vec<u32>> {
    let mut units: Vec<(u64, usize, u32)> = experiments
        .iter()
        .enumerate()
        .flat_map(|(cell, e)| {
            let cost = cost(e);
            (0..e.seeds).map(move |seed| (cost, cell, seed))
        })
        .collect();
    // Costliest first; then in the cells' and seeds' own order.
    units.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut load = vec![0u64; count as usize];
    let mut shards: Vec<Vec<u32>> = experiments
        .iter()
        .map(|e| vec![0; e.seeds as usize])
        .collect();
    for (cost, cell, seed) in units {
        let lightest = (0..load.len()).min_by_key(|&s| (load[s], s)).unwrap_or(0);
        load[lightest] += cost;
        shards[cell][seed as usize] = lightest as u32 + 1;
    }
    shards
}

/// How far the busiest of `count` shards' measured work exceeds the mean, as a fraction, when
/// the split weighs each seed with `cost` and `seconds[cell][seed]` is what each seed took.
pub fn busiest_excess(
    count: u32,
    experiments: &[&Experiment],
    cost: &dyn Fn(&Experiment) -> u64,
    seconds: &[Vec<f64>],
) -> f64 {
    let mut load = vec![0.0; count as usize];
    for (shards, seconds) in split(count, experiments, cost).iter().zip(seconds) {
        for (shard, seconds) in shards.iter().zip(seconds) {
            load[*shard as usize - 1] += seconds;
        }
    }
    let mean = load.iter().sum::<f64>() / f64::from(count);
    load.iter().copied().fold(0.0, f64::max) / mean - 1.0
}

/// The expected work of one seed of `experiment`, in microseconds: the measured seconds of its
/// solvers in the shipped table, estimated from the cell's size where it has none.
pub fn expected_cost(experiment: &Experiment) -> u64 {
    microseconds(CostTable::shipped().cell_cost(experiment).seconds)
}

/// The work of one seed of `experiment` by its size alone, in microseconds at one per unit of
/// size per solver: the split before costs were measured (an aircraft seed is about twenty
/// cart-pole seeds), kept to compare with.
pub fn size_cost(experiment: &Experiment) -> u64 {
    microseconds(experiment.solvers.len() as f64 * costs::size(experiment) * 1e-6)
}

fn microseconds(seconds: f64) -> u64 {
    ((seconds * 1e6).round() as u64).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::Registry;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let pairs: Vec<(String, String)> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |key| pairs.iter().find(|(k, _)| k == key).map(|(_, v)| v.clone())
    }

    #[test]
    fn shards_parse_as_index_over_count() {
        assert_eq!("3/8".parse(), Ok(Shard { index: 3, count: 8 }));
        for bad in ["0/8", "9/8", "3", "a/b", "3/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_slurm_array_task_is_its_shard_whatever_the_array_starts_at_and_steps_by() {
        let shard = |pairs: &[(&str, &str)]| Shard::from_slurm(env(pairs));
        assert_eq!(shard(&[]), Ok(None));
        let array = [
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
        ];
        let task = |id: &'static str, step: &'static str| {
            let mut pairs = array.to_vec();
            pairs.extend([("SLURM_ARRAY_TASK_ID", id), ("SLURM_ARRAY_TASK_STEP", step)]);
            shard(&pairs)
        };
        assert_eq!(task("10", "1"), Ok(Some(Shard { index: 1, count: 4 })));
        assert_eq!(task("13", "1"), Ok(Some(Shard { index: 4, count: 4 })));
        assert_eq!(task("16", "2"), Ok(Some(Shard { index: 4, count: 4 })));
        assert!(task("11", "2").is_err());
        assert!(task("14", "1").is_err());
        assert!(task("x", "1").is_err());
    }

    #[test]
    fn every_unit_goes_to_exactly_one_shard_and_the_work_is_balanced() {
        let registry = Registry::builtin();
        let load = |text: &str, seeds: u32| {
            let text = text.replace("seeds = 150", &format!("seeds = {seeds}"));
            Experiment::from_toml(&text, &registry).unwrap()
        };
        let cartpole = include_str!("../experiments/table1/cartpole-full.toml");
        let aircraft = include_str!("../experiments/table1/aircraft-full.toml");
        let cells = [load(cartpole, 40), load(aircraft, 6), load(cartpole, 7)];
        let cells: Vec<&Experiment> = cells.iter().collect();
        for count in [1, 3, 8] {
            let shards: Vec<Vec<BTreeSet<u32>>> = (1..=count)
                .map(|index| Shard { index, count }.seeds_of(&cells))
                .collect();
            let mut loads = Vec::new();
            for (c, cell) in cells.iter().enumerate() {
                let mut seen: Vec<u32> = shards.iter().flat_map(|s| s[c].iter().copied()).collect();
                seen.sort();
                assert_eq!(seen, (0..cell.seeds).collect::<Vec<_>>(), "{count} shards");
            }
            for shard in &shards {
                let work: u64 = shard
                    .iter()
                    .zip(&cells)
                    .map(|(seeds, e)| seeds.len() as u64 * expected_cost(e))
                    .sum();
                loads.push(work);
            }
            let largest_unit = cells.iter().map(|e| expected_cost(e)).max().unwrap();
            let (min, max) = (loads.iter().min().unwrap(), loads.iter().max().unwrap());
            assert!(max - min <= largest_unit, "{count} shards: {loads:?}");
        }
    }
}
