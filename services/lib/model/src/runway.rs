//! Surfaces and runways.
//!
//! A [`Surface`] is a named Pacejka curve ([`crate::tyre`]) with its optimal slip and peak
//! friction computed once from the curve. A [`Runway`] is an ordered list of [`Segment`]s, each a
//! surface index and an end given either in seconds of braking or in metres of travel; the last
//! segment has no end and runs to the stop. The segment in force is tracked by an index that
//! only moves forward ([`Runway::advance`]): segment `j` holds until its own end is reached,
//! which makes lists that mix time and distance ends unambiguous.
//!
//! The paper's mixed runway (section IV.B.1) is dry for 0–5 s, wet for 5–10 s and ice after:
//! [`Runway::paper_mixed`].

use crate::tyre::Pacejka;

/// A named friction curve with its optimal slip and peak friction.
#[derive(Clone, Debug, PartialEq)]
pub struct Surface {
    pub name: String,
    pub curve: Pacejka,
    /// λ_opt, the argmax of the curve.
    pub optimal_slip: f64,
    /// μ(λ_opt).
    pub peak_mu: f64,
}

impl Surface {
    pub fn new(name: impl Into<String>, curve: Pacejka) -> Self {
        Self { name: name.into(), optimal_slip: curve.optimal_slip(), peak_mu: curve.peak_mu(), curve }
    }

    /// The paper's three surfaces, in the order dry, wet, ice (index 0, 1, 2).
    pub fn paper_set() -> Vec<Surface> {
        vec![Surface::new("dry", Pacejka::DRY), Surface::new("wet", Pacejka::WET), Surface::new("ice", Pacejka::ICE)]
    }
}

/// Where a segment ends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SegmentEnd {
    /// At this many seconds after the start of braking.
    Time(f64),
    /// At this many metres of travel from the start of braking.
    Distance(f64),
}

impl SegmentEnd {
    /// Has the end been reached at braking time `t` (s) and travelled distance `x` (m)?
    #[inline]
    pub fn reached(&self, t: f64, x: f64) -> bool {
        match *self {
            Self::Time(end) => t >= end,
            Self::Distance(end) => x >= end,
        }
    }
}

/// One stretch of runway: a surface (an index into [`Runway::surfaces`]) and its end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub surface: usize,
    /// `None` only for the last segment: it runs to the stop.
    pub end: Option<SegmentEnd>,
}

/// Surfaces and the ordered segments that use them.
#[derive(Clone, Debug, PartialEq)]
pub struct Runway {
    pub surfaces: Vec<Surface>,
    pub segments: Vec<Segment>,
}

impl Runway {
    /// The paper's mixed runway: dry 0–5 s, wet 5–10 s, ice after.
    pub fn paper_mixed() -> Self {
        Self {
            surfaces: Surface::paper_set(),
            segments: vec![
                Segment { surface: 0, end: Some(SegmentEnd::Time(5.0)) },
                Segment { surface: 1, end: Some(SegmentEnd::Time(10.0)) },
                Segment { surface: 2, end: None },
            ],
        }
    }

    /// A runway of one surface of the paper's set (0 dry, 1 wet, 2 ice).
    pub fn uniform(surfaces: Vec<Surface>, surface: usize) -> Self {
        Self { surfaces, segments: vec![Segment { surface, end: None }] }
    }

    /// The index of the segment in force at (`t`, `x`), moving forward from `current`.
    #[inline]
    pub fn advance(&self, mut current: usize, t: f64, x: f64) -> usize {
        while let Some(end) = self.segments[current].end {
            if !end.reached(t, x) || current + 1 >= self.segments.len() {
                break;
            }
            current += 1;
        }
        current
    }

    /// The surface of segment `segment`.
    #[inline]
    pub fn surface_of(&self, segment: usize) -> &Surface {
        &self.surfaces[self.segments[segment].surface]
    }

    /// Look a surface up by name.
    pub fn surface_index(&self, name: &str) -> Option<usize> {
        self.surfaces.iter().position(|s| s.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixed_runway_switches_at_five_and_ten_seconds() {
        let rw = Runway::paper_mixed();
        let mut seg = 0;
        let mut names = Vec::new();
        for k in 0..=2400 {
            let t = k as f64 * 0.005;
            seg = rw.advance(seg, t, 0.0);
            names.push((t, rw.surface_of(seg).name.clone()));
        }
        assert_eq!(names[999].1, "dry");
        assert_eq!(names[1000].1, "wet");
        assert_eq!(names[1999].1, "wet");
        assert_eq!(names[2000].1, "ice");
        assert_eq!(names[2400].1, "ice");
    }

    #[test]
    fn mixed_time_and_distance_ends_advance_in_order() {
        let rw = Runway {
            surfaces: Surface::paper_set(),
            segments: vec![
                Segment { surface: 0, end: Some(SegmentEnd::Distance(100.0)) },
                Segment { surface: 1, end: Some(SegmentEnd::Time(3.0)) },
                Segment { surface: 2, end: None },
            ],
        };
        // time end of segment 1 already passed when the distance end of segment 0 is reached:
        // both are crossed at once
        assert_eq!(rw.advance(0, 4.0, 99.0), 0);
        assert_eq!(rw.advance(0, 4.0, 100.0), 2);
        assert_eq!(rw.advance(0, 2.0, 100.0), 1);
        assert_eq!(rw.surface_index("wet"), Some(1));
        assert_eq!(rw.surface_index("snow"), None);
    }
}
