//! The evaluation protocol's split of a data set's measured (view, light) pairs into three
//! disjoint, seeded sets: **train** (what a representation is fitted on), **validation** (what
//! every choice is made on: learning rates, widths, losses, steps, a baseline's interpolation)
//! and **test** (what results are reported on, and nothing else sees).
//!
//! One seeded shuffle of the pairs gives all three: its first `test_fraction` is the test set,
//! the next `validation_fraction` the validation set, the rest the training set. Every
//! representation of a comparison uses the same split (same pairs, same seed), and a model file
//! records it ([`SplitRecord`]), so `btf eval` judges a model on the pairs it never saw.
//! Files written before the split had three sets recorded only their held-out pairs, which are
//! this shuffle's test set.
//!
//! ```
//! use btf_core::split::{PairSet, Split};
//! let s = Split::new(81 * 81, 1)?;
//! assert_eq!(s.pairs(PairSet::Test).len(), 328);
//! assert_eq!(s.pairs(PairSet::Validation).len(), 328);
//! assert_eq!(s.pairs(PairSet::Train).len(), 81 * 81 - 656);
//! # Ok::<(), btf_core::Error>(())
//! ```

use serde::{Deserialize, Serialize};

use glam::Vec3;

use crate::error::{Error, Result};
use crate::model::Query;
use crate::position::PlanePoint;
use crate::rng::Rng;
use crate::samples::{SampleIndex, SampleSource};

/// The share of pairs in the test set.
pub const TEST_FRACTION: f32 = 0.05;
/// The share of pairs in the validation set.
pub const VALIDATION_FRACTION: f32 = 0.05;

/// Which set of pairs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum PairSet {
    /// Reported results: never trained or chosen on.
    Test,
    /// Choices: learning rates, widths, steps, a baseline's interpolation.
    Validation,
    /// Fitting.
    Train,
}

impl PairSet {
    /// The name (`test`, `validation`, `train`).
    pub fn name(self) -> &'static str {
        match self {
            PairSet::Test => "test",
            PairSet::Validation => "validation",
            PairSet::Train => "train",
        }
    }
}

/// The three sets of a data set's pairs (pair = view * lights + light).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Split {
    /// The shuffle's seed.
    pub seed: u64,
    /// Pairs a representation is fitted on.
    pub train: Vec<u32>,
    /// Pairs choices are made on.
    pub validation: Vec<u32>,
    /// Pairs results are reported on.
    pub test: Vec<u32>,
}

/// What a model file records of its split (metadata `training.split`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitRecord {
    /// The shuffle's seed.
    pub seed: u64,
    /// The validation pairs.
    pub validation: Vec<u32>,
    /// The test pairs.
    pub test: Vec<u32>,
}

impl Split {
    /// The protocol's split of `n_pairs` pairs ([`TEST_FRACTION`], [`VALIDATION_FRACTION`]).
    pub fn new(n_pairs: usize, seed: u64) -> Result<Self> {
        Self::with_fractions(n_pairs, TEST_FRACTION, VALIDATION_FRACTION, seed)
    }

    /// A split with other fractions (each set of a non-zero fraction gets at least one pair, the
    /// training set at least one).
    pub fn with_fractions(n_pairs: usize, test: f32, validation: f32, seed: u64) -> Result<Self> {
        if !(0.0..1.0).contains(&test) || !(0.0..1.0).contains(&validation) || test + validation >= 1.0 {
            return Err(Error::InvalidArgument(format!(
                "test fraction {test} and validation fraction {validation}: each in [0, 1), together below 1"
            )));
        }
        if n_pairs > u32::MAX as usize {
            return Err(Error::InvalidSize(format!("{n_pairs} pairs exceed u32 indexing")));
        }
        let mut order: Vec<u32> = (0..n_pairs as u32).collect();
        let mut rng = Rng::new(seed ^ 0x5A17);
        for i in (1..order.len()).rev() {
            order.swap(i, rng.below(i as u32 + 1) as usize);
        }
        let count = |f: f32| if f > 0.0 && n_pairs > 2 { ((n_pairs as f32 * f).round() as usize).max(1) } else { 0 };
        let n_test = count(test).min(n_pairs.saturating_sub(1));
        let n_val = count(validation).min(n_pairs.saturating_sub(1 + n_test));
        Ok(Self {
            seed,
            test: order[..n_test].to_vec(),
            validation: order[n_test..n_test + n_val].to_vec(),
            train: order[n_test + n_val..].to_vec(),
        })
    }

    /// The pairs of `set`.
    pub fn pairs(&self, set: PairSet) -> &[u32] {
        match set {
            PairSet::Test => &self.test,
            PairSet::Validation => &self.validation,
            PairSet::Train => &self.train,
        }
    }

    /// Every pair not trained on: validation, then test.
    pub fn held_out(&self) -> Vec<u32> {
        [self.validation.as_slice(), self.test.as_slice()].concat()
    }

    /// What a model file records.
    pub fn record(&self) -> SplitRecord {
        SplitRecord { seed: self.seed, validation: self.validation.clone(), test: self.test.clone() }
    }
}

impl SplitRecord {
    /// The pairs of `set` (the training set is every other pair: not recorded).
    pub fn pairs(&self, set: PairSet) -> Option<&[u32]> {
        match set {
            PairSet::Test => Some(&self.test),
            PairSet::Validation => Some(&self.validation),
            PairSet::Train => None,
        }
    }
}

/// Up to `max` samples of `pairs` (every texel of every pair, evenly strided) as queries at
/// texel centres and the source's values there: what a baseline's choices are scored on.
pub fn sample_pairs(src: &dyn SampleSource, pairs: &[u32], max: usize) -> (Vec<Query>, Vec<Vec3>) {
    let (w, h) = (src.width(), src.height());
    let nl = src.lights().len() as u32;
    let texels = w as u64 * h as u64;
    let total = pairs.len() as u64 * texels;
    let stride = total.div_ceil(max.max(1) as u64).max(1);
    let idx: Vec<SampleIndex> = (0..total)
        .step_by(stride as usize)
        .map(|i| {
            let p = pairs[(i / texels) as usize];
            let t = (i % texels) as u32;
            SampleIndex { view: p / nl, light: p % nl, x: t % w, y: t / w }
        })
        .collect();
    let mut reference = vec![Vec3::ZERO; idx.len()];
    src.sample_batch(&idx, &mut reference);
    let queries = idx
        .iter()
        .map(|s| {
            let uv = crate::model::plane::texel_centre(s.x, s.y, w, h);
            Query::new(
                PlanePoint::from_uv(uv),
                src.views().directions()[s.view as usize],
                src.lights().directions()[s.light as usize],
            )
        })
        .collect();
    (queries, reference)
}

/// The summed squared error of `out` against `reference` (f64).
pub fn squared_error(out: &[Vec3], reference: &[Vec3]) -> f64 {
    out.iter().zip(reference).map(|(o, r)| (*o - *r).length_squared() as f64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_are_disjoint_and_cover_every_pair() {
        let s = Split::new(151 * 151, 7).unwrap();
        let mut all: Vec<u32> = s.train.iter().chain(&s.validation).chain(&s.test).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..151 * 151).collect::<Vec<u32>>());
        assert_eq!(s.test.len(), 1140);
        assert_ne!(Split::new(151 * 151, 8).unwrap().test, s.test, "another seed, another split");
        assert_eq!(Split::new(151 * 151, 7).unwrap(), s, "seeded");
    }

    #[test]
    fn the_test_set_is_what_older_files_held_out() {
        // The pairs `heldout_split(n, 0.05, seed)` held out are this split's test set.
        let (_, held) = crate::model::train::heldout_split(81 * 81, 0.05, 3);
        assert_eq!(Split::new(81 * 81, 3).unwrap().test, held);
    }

    #[test]
    fn small_sets_keep_a_training_pair() {
        let s = Split::new(3, 1).unwrap();
        assert_eq!((s.test.len(), s.validation.len(), s.train.len()), (1, 1, 1));
        let s = Split::new(1, 1).unwrap();
        assert_eq!(s.train.len(), 1);
        assert!(Split::with_fractions(10, 0.6, 0.5, 1).is_err());
    }
}
