//! Surfaces and runways.
//!
//! A [`Surface`] is a named Pacejka curve ([`crate::tyre`]) with its optimal slip and peak
//! friction computed once from the curve. A [`Runway`] is an ordered list of [`Segment`]s, each
//! the surface under every main wheel (one index per wheel: a split-μ stretch has different ones
//! under the left and the right gear) and an end given either in seconds of braking or in metres
//! of travel; the last
//! segment has no end and runs to the stop. The segment in force is tracked by an index that
//! only moves forward ([`Runway::advance`]): segment `j` holds until its own end is reached,
//! which makes lists that mix time and distance ends unambiguous.
//!
//! The paper's mixed runway (section IV.B.1) is dry for 0–5 s, wet for 5–10 s and ice after:
//! [`Runway::paper_mixed`].

use crate::WHEELS;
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

/// The wheel whose surface (`under[i]`, an index into `surfaces`) has the least peak friction,
/// the first of equals.
pub fn worst_wheel(surfaces: &[Surface], under: &[usize; WHEELS]) -> usize {
    let peak = |i: usize| surfaces[under[i]].peak_mu;
    (1..WHEELS).fold(0, |w, i| if peak(i) < peak(w) { i } else { w })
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

/// One stretch of runway: the surface under each main wheel (indices into
/// [`Runway::surfaces`], in the order of [`crate::WHEEL_NAMES`]) and its end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub surfaces: [usize; WHEELS],
    /// `None` only for the last segment: it runs to the stop.
    pub end: Option<SegmentEnd>,
}

impl Segment {
    /// A stretch with the same surface under every wheel.
    pub fn uniform(surface: usize, end: Option<SegmentEnd>) -> Self {
        Self { surfaces: [surface; WHEELS], end }
    }

    /// The surface under every wheel, if they all agree (`None`: split).
    pub fn common(&self) -> Option<usize> {
        let s = self.surfaces[0];
        self.surfaces.iter().all(|&x| x == s).then_some(s)
    }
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
                Segment::uniform(0, Some(SegmentEnd::Time(5.0))),
                Segment::uniform(1, Some(SegmentEnd::Time(10.0))),
                Segment::uniform(2, None),
            ],
        }
    }

    /// A runway of one surface of the paper's set (0 dry, 1 wet, 2 ice).
    pub fn uniform(surfaces: Vec<Surface>, surface: usize) -> Self {
        Self { surfaces, segments: vec![Segment::uniform(surface, None)] }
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

    /// The surface under wheel `wheel` on segment `segment`.
    #[inline]
    pub fn surface_of(&self, segment: usize, wheel: usize) -> &Surface {
        &self.surfaces[self.segments[segment].surfaces[wheel]]
    }

    /// The friction curve under each wheel on segment `segment`.
    #[inline]
    pub fn curves(&self, segment: usize) -> [Pacejka; WHEELS] {
        self.segments[segment].surfaces.map(|s| self.surfaces[s].curve)
    }

    /// The surface of least peak friction under any wheel on segment `segment` (the surface of
    /// the whole stretch when the wheels agree).
    pub fn worst_of(&self, segment: usize) -> usize {
        let under = &self.segments[segment].surfaces;
        under[worst_wheel(&self.surfaces, under)]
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
            names.push((t, rw.surface_of(seg, 0).name.clone()));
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
                Segment::uniform(0, Some(SegmentEnd::Distance(100.0))),
                Segment::uniform(1, Some(SegmentEnd::Time(3.0))),
                Segment::uniform(2, None),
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

    #[test]
    fn a_split_segment_has_no_common_surface_and_its_worst_is_the_lowest_peak() {
        let rw =
            Runway { surfaces: Surface::paper_set(), segments: vec![Segment { surfaces: [2, 2, 0, 1], end: None }] };
        assert_eq!(rw.segments[0].common(), None);
        assert_eq!(Segment::uniform(1, None).common(), Some(1));
        assert_eq!(rw.worst_of(0), 2);
        assert_eq!(rw.curves(0), [Pacejka::ICE, Pacejka::ICE, Pacejka::DRY, Pacejka::WET]);
        assert_eq!(rw.surface_of(0, 3).name, "wet");
    }
}
