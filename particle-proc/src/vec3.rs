//! Small 3-vector helpers on `[f64; 3]` (no external linear-algebra types in the hot loops),
//! and the scalar minimum and maximum those loops use.

pub type V3 = [f64; 3];

#[inline(always)]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline(always)]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// `a + s b`.
#[inline(always)]
pub fn axpy(a: V3, s: f64, b: V3) -> V3 {
    [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
}
#[inline(always)]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline(always)]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// `f64::min` for numbers in one instruction (`minsd`) instead of three: the smaller of a cap
/// `a` and a value `b`; differs only when the cap is NaN (a state already lost).
#[inline(always)]
pub fn min(a: f64, b: f64) -> f64 {
    if b < a { b } else { a }
}
/// `f64::max` for numbers in one instruction (`maxsd`): the running maximum `m` and a value
/// `v`; a NaN `v` leaves `m`, as `f64::max` does.
#[inline(always)]
pub fn max(m: f64, v: f64) -> f64 {
    if v > m { v } else { m }
}
