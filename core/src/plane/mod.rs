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

pub mod preimage;

pub use preimage::{SurfelPlaneRecognizer, SIMPLEST_NORMAL_MAX_DENOMINATOR};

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

    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
