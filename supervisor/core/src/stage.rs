//! The four stages of the loop and a value per stage.

use std::fmt;
use std::ops::{Index, IndexMut};
use std::str::FromStr;

/// The stages of the loop, in the order a sample passes them. The discriminant is the wire's
/// `u32` (heartbeats, acknowledgement masks).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    Plant = 0,
    Estimator = 1,
    Identifier = 2,
    Nmpc = 3,
}

impl Stage {
    pub const ALL: [Stage; 4] = [Stage::Plant, Stage::Estimator, Stage::Identifier, Stage::Nmpc];
    /// The stages between the plant's sample and its torque.
    pub const CHAIN: [Stage; 3] = [Stage::Estimator, Stage::Identifier, Stage::Nmpc];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Plant => "plant",
            Stage::Estimator => "estimator",
            Stage::Identifier => "identifier",
            Stage::Nmpc => "nmpc",
        }
    }

    /// The stage whose output this one takes (the plant: none, it takes the NMPC's torque
    /// outside the chain).
    pub fn upstream(self) -> Option<Stage> {
        match self {
            Stage::Plant => None,
            Stage::Estimator => Some(Stage::Plant),
            Stage::Identifier => Some(Stage::Estimator),
            Stage::Nmpc => Some(Stage::Identifier),
        }
    }

    /// The stages that consume what this one publishes (who must reject its NaN).
    pub fn consumers(self) -> &'static [Stage] {
        match self {
            Stage::Plant => &[Stage::Estimator],
            Stage::Estimator => &[Stage::Identifier, Stage::Nmpc],
            Stage::Identifier => &[Stage::Nmpc],
            Stage::Nmpc => &[Stage::Plant],
        }
    }

    /// The stage of wire value `v`.
    pub fn from_u32(v: u32) -> Option<Stage> {
        Stage::ALL.get(v as usize).copied()
    }
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.name())
    }
}

/// A name that is not a stage's.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownStage(pub String);

impl fmt::Display for UnknownStage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown service {:?}: expected plant, estimator, identifier or nmpc", self.0)
    }
}

impl std::error::Error for UnknownStage {}

impl FromStr for Stage {
    type Err = UnknownStage;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Stage::ALL.into_iter().find(|st| st.name() == s).ok_or_else(|| UnknownStage(s.to_string()))
    }
}

/// One `T` per stage, addressed by [`Stage`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PerStage<T>([T; 4]);

impl<T> PerStage<T> {
    /// Each stage's value from `f(stage)`.
    pub fn from_fn(mut f: impl FnMut(Stage) -> T) -> Self {
        Self(Stage::ALL.map(&mut f))
    }

    /// The values in [`Stage::ALL`] order.
    pub fn values(&self) -> impl Iterator<Item = &T> {
        self.0.iter()
    }

    /// Each stage with its value.
    pub fn iter(&self) -> impl Iterator<Item = (Stage, &T)> {
        Stage::ALL.into_iter().zip(self.0.iter())
    }

    /// Each stage with its value, mutably.
    pub fn iter_mut(&mut self) -> impl Iterator<Item = (Stage, &mut T)> {
        Stage::ALL.into_iter().zip(self.0.iter_mut())
    }

    pub fn map<U>(self, f: impl FnMut(T) -> U) -> PerStage<U> {
        PerStage(self.0.map(f))
    }

    /// The values as an array in [`Stage::ALL`] order.
    pub fn into_array(self) -> [T; 4] {
        self.0
    }
}

impl<T> Index<Stage> for PerStage<T> {
    type Output = T;

    fn index(&self, s: Stage) -> &T {
        &self.0[s as usize]
    }
}

impl<T> IndexMut<Stage> for PerStage<T> {
    fn index_mut(&mut self, s: Stage) -> &mut T {
        &mut self.0[s as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_the_wire_value_is_the_order() {
        for (i, s) in Stage::ALL.into_iter().enumerate() {
            assert_eq!(s.name().parse::<Stage>(), Ok(s));
            assert_eq!(Stage::from_u32(i as u32), Some(s));
            assert_eq!(s as usize, i);
        }
        assert_eq!(Stage::from_u32(4), None);
        let e = "brakes".parse::<Stage>().unwrap_err();
        assert!(e.to_string().contains("\"brakes\"") && e.to_string().contains("nmpc"), "{e}");
        for s in Stage::CHAIN {
            assert!(s.upstream().is_some());
        }
    }

    #[test]
    fn per_stage_values_are_addressed_by_their_stage() {
        let mut p = PerStage::from_fn(|s| s.name().len());
        p[Stage::Nmpc] += 10;
        assert_eq!(p[Stage::Plant], 5);
        assert_eq!(p[Stage::Nmpc], 14);
        let names: Vec<_> = p.iter().map(|(s, _)| s.name()).collect();
        assert_eq!(names, ["plant", "estimator", "identifier", "nmpc"]);
    }
}
