//! Digital planes and their recognisers.
//!
//! A *naive* digital plane of normal `(a, b, c)` (integers, gcd 1) is the set of integer
//! points with `0 <= a x + b y + c z + mu < max(|a|, |b|, |c|)`; a *standard* plane has the
//! bound `|a| + |b| + |c|`; a *thick* plane of thickness `t = p / q` (a multiple of the
//! naive or standard base) has the bound `ceil(t * base)`, since `a x + b y + c z + mu` is
//! an integer below `t * base` (see [`DigitalPlane`]).
//!
//! Every recogniser follows DGtal's incremental contract ([`PlaneRecognizer`]): `extend`
//! adds a point iff the set stays a piece of a digital plane of the recogniser's kind and
//! thickness, and otherwise leaves the state exactly as it was; `is_extendable` answers the
//! same question without mutating.
//!
//! Modules: [`preimage`] holds the surfel-aware recogniser used by the segmentation (points
//! come with a surfel direction that fixes the outward orientation).

pub mod deferred;
pub mod preimage;
pub use deferred::DeferredRecognizer;

pub use preimage::{
    rational_normal, SurfelPlaneRecognizer, NO_DIRECTION, SIMPLEST_NORMAL_MAX_DENOMINATOR,
};

use crate::error::CoreResult;

/// Which base thickness a digital plane has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PlaneKind {
    /// Base thickness `max(|a|, |b|, |c|)`: one point per column of the dominant axis.
    Naive,
    /// Base thickness `|a| + |b| + |c|`: 6-connected, no tunnels.
    Standard,
}

/// A coordinate axis, for recognisers told the dominant axis of the normal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    X = 0,
    Y = 1,
    Z = 2,
}

/// Check a recogniser's thickness `num / den` (a multiple of the base thickness): it must
/// be a fraction at least 1. `who` names the recogniser in the error.
pub fn check_thickness(who: &str, num: u32, den: u32) -> CoreResult<()> {
    if den == 0 || num < den {
        return Err(crate::error::CoreError::InvalidInput(format!(
            "{who}: thickness {num}/{den} must be a fraction >= 1"
        )));
    }
    Ok(())
}

/// An exact digital plane: every point `p` of it has `0 <= normal . p + mu < bound`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DigitalPlane {
    /// Integer normal, gcd-reduced.
    pub normal: [i64; 3],
    pub mu: i64,
    pub bound: i64,
}

impl DigitalPlane {
    /// Whether `p` is a point of this plane (checked arithmetic; `None` on overflow).
    pub fn contains(&self, p: [i64; 3]) -> Option<bool> {
        let mut value = self.mu as i128;
        for (n, x) in self.normal.iter().zip(p) {
            value = value.checked_add((*n as i128).checked_mul(x as i128)?)?;
        }
        Some(0 <= value && value < self.bound as i128)
    }
}

/// Bytes held by a recogniser's state (see [`PlaneRecognizer::memory`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateMemory {
    /// The struct itself plus the search domains: independent of the number of points.
    pub domain: usize,
    /// The stored points (allocated capacity), kept to re-check them after a cut.
    pub points: usize,
}

/// The incremental recognition contract shared by every point recogniser.
///
/// Implementations state their complexity and the coordinate range in which they are
/// exact; outside it they return [`crate::error::CoreError::Overflow`], never a wrong
/// answer.
pub trait PlaneRecognizer: Clone {
    /// Add `p` if the points plus `p` are still a piece of a digital plane; on `false` the
    /// state is exactly as before the call.
    fn extend(&mut self, p: [i64; 3]) -> CoreResult<bool>;

    /// Add all of `points` or none of them.
    fn extend_many(&mut self, points: &[[i64; 3]]) -> CoreResult<bool>;

    /// Whether `extend(p)` would succeed; never mutates.
    fn is_extendable(&self, p: [i64; 3]) -> CoreResult<bool>;

    /// A digital plane holding every point added so far (`None` while there are none).
    fn plane(&self) -> Option<DigitalPlane>;

    /// Number of points added (repeated points count once or more, as stored).
    fn len(&self) -> usize;

    /// Memory held by the state, in bytes: what does not grow with the number of points
    /// (the search domains and the certificate), and the stored points.
    fn memory(&self) -> StateMemory;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

pub mod chord;
pub mod coba;
mod hull;
mod polygon;

#[cfg(test)]
mod tests {
    //! COBA and the chords recogniser are independent implementations: on random small
    //! sets (planes, perturbed planes, arbitrary points) they must give the same answer,
    //! batch and incremental alike, and their planes must hold every point.
    use super::chord::ChordRecognizer;
    use super::coba::{is_digital_plane, CobaRecognizer};
    use super::*;

    use crate::testing::Rng;

    fn random_set(rng: &mut Rng) -> Vec<[i64; 3]> {
        let n = rng.range(1, 8) as usize;
        if rng.next().is_multiple_of(2) {
            return (0..n).map(|_| [0; 3].map(|_| rng.range(-2, 2))).collect();
        }
        // A piece of a random naive plane, maybe with one point moved.
        let c = rng.range(1, 6);
        let (a, b, mu) = (rng.range(-c, c), rng.range(-c, c), rng.range(-9, 9));
        let mut points: Vec<[i64; 3]> = (0..n)
            .map(|_| {
                let (x, y) = (rng.range(-3, 3), rng.range(-3, 3));
                [x, y, -(a * x + b * y + mu).div_euclid(c)]
            })
            .collect();
        if rng.next().is_multiple_of(2) {
            let k = rng.range(0, n as i64 - 1) as usize;
            points[k][rng.range(0, 2) as usize] += rng.range(-2, 2);
        }
        let axis = rng.range(0, 2) as usize;
        points.iter_mut().for_each(|p| p.swap(axis, 2));
        points
    }

    fn incremental<R: PlaneRecognizer>(mut r: R, points: &[[i64; 3]]) -> bool {
        let mut all = true;
        for &p in points {
            all &= r.extend(p).unwrap();
        }
        if all {
            let plane = r.plane().unwrap();
            assert!(points.iter().all(|&p| plane.contains(p) == Some(true)));
        }
        all
    }

    fn cross_check(cases: usize, seed: u64) {
        let mut rng = Rng(seed);
        let setups = [
            (PlaneKind::Naive, 1, 1),
            (PlaneKind::Naive, 3, 2),
            (PlaneKind::Standard, 1, 1),
        ];
        let mut planes = 0;
        for case in 0..cases {
            let points = random_set(&mut rng);
            let (kind, num, den) = setups[case % setups.len()];
            let batch = is_digital_plane(&points, kind, None, num, den).unwrap();
            let chord = ChordRecognizer::new(kind, None, num, den).unwrap();
            let mut chord_batch = chord.clone();
            let chord_answer = chord_batch.extend_many(&points).unwrap();
            assert_eq!(
                batch.is_some(),
                chord_answer,
                "{kind:?} {num}/{den} {points:?}"
            );
            if let Some(plane) = batch {
                planes += 1;
                assert!(points.iter().all(|&p| plane.contains(p) == Some(true)));
            }
            if case % 4 == 0 {
                let coba = CobaRecognizer::new(kind, None, num, den).unwrap();
                assert_eq!(incremental(coba, &points), chord_answer, "{points:?}");
                assert_eq!(incremental(chord, &points), chord_answer, "{points:?}");
            }
        }
        // Both answers must be exercised.
        assert!(
            planes > cases / 5 && planes < cases * 4 / 5,
            "{planes} planes of {cases}"
        );
    }

    #[test]
    fn coba_and_chords_agree_on_100k_random_sets() {
        cross_check(100_000, 1);
    }

    #[test]
    #[ignore = "long run: cargo test --release -- --ignored coba_and_chords_agree_on_a_million"]
    fn coba_and_chords_agree_on_a_million_random_sets() {
        cross_check(1_000_000, 2);
    }
}
