//! Checked integer arithmetic shared by the exact stages (plane recognition, lattice
//! tools, facets): every overflow becomes `CoreError::Overflow`, never a wrapped value.

/// Define `add`, `sub`, `mul`, `neg` and `to_i64` on `i128` in the calling module, each
/// returning `CoreError::Overflow(what)` instead of overflowing. A macro rather than
/// functions taking a label, so the call sites stay `add(a, b)?` and each stage names
/// itself in its errors.
macro_rules! checked_i128 {
    ($vis:vis, $what:expr) => {
        #[allow(dead_code)]
        #[inline]
        $vis fn add(a: i128, b: i128) -> $crate::error::CoreResult<i128> {
            a.checked_add(b).ok_or($crate::error::CoreError::Overflow($what))
        }
        #[allow(dead_code)]
        #[inline]
        $vis fn sub(a: i128, b: i128) -> $crate::error::CoreResult<i128> {
            a.checked_sub(b).ok_or($crate::error::CoreError::Overflow($what))
        }
        #[allow(dead_code)]
        #[inline]
        $vis fn mul(a: i128, b: i128) -> $crate::error::CoreResult<i128> {
            a.checked_mul(b).ok_or($crate::error::CoreError::Overflow($what))
        }
        #[allow(dead_code)]
        #[inline]
        $vis fn neg(a: i128) -> $crate::error::CoreResult<i128> {
            a.checked_neg().ok_or($crate::error::CoreError::Overflow($what))
        }
        #[allow(dead_code)]
        #[inline]
        $vis fn to_i64(a: i128) -> $crate::error::CoreResult<i64> {
            i64::try_from(a).map_err(|_| $crate::error::CoreError::Overflow($what))
        }
    };
}
pub(crate) use checked_i128;

/// `gcd(|a|, |b|)`, `0` for `(0, 0)`; never panics (works on the unsigned magnitudes).
pub fn gcd(a: i128, b: i128) -> i128 {
    let (mut a, mut b) = (a.unsigned_abs(), b.unsigned_abs());
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a as i128
}

#[cfg(test)]
mod tests {
    use super::*;

    mod ops {
        super::checked_i128!(pub(super), "test");
    }

    #[test]
    fn overflow_is_an_error_not_a_wrap() {
        use crate::error::CoreError;
        assert_eq!(ops::add(i128::MAX, 1), Err(CoreError::Overflow("test")));
        assert_eq!(ops::sub(i128::MIN, 1), Err(CoreError::Overflow("test")));
        assert_eq!(ops::mul(i128::MAX, 2), Err(CoreError::Overflow("test")));
        assert_eq!(ops::neg(i128::MIN), Err(CoreError::Overflow("test")));
        assert_eq!(ops::to_i64(1 << 70), Err(CoreError::Overflow("test")));
        assert_eq!(ops::mul(-6, 7), Ok(-42));
        assert_eq!(ops::to_i64(-5), Ok(-5));
    }

    #[test]
    fn gcd_of_signed_values() {
        assert_eq!(gcd(-12, 18), 6);
        assert_eq!(gcd(0, -7), 7);
        assert_eq!(gcd(0, 0), 0);
        assert_eq!(gcd(i128::MIN, 6), 2);
    }
}
