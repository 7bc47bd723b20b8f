//! Field sets exchanged at the coupling-grid nodes ("model only what a scene requires").
//!
//! A [`FieldMask`] names which fields a message carries; the payload is the fields in bit
//! order, each component a contiguous array of `n_nodes` values in grid order.

use std::fmt;

/// One field that can travel on the coupling grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum Field {
    /// Fluid velocity u (3 components).
    Velocity = 0,
    /// Pressure gradient ∇p of the periodic pressure, *without* the imposed mean gradient G
    /// (the particle side adds G itself, docs/physics.md note on eq. 8). Needed only by F_un.
    PressureGradient = 1,
    /// Vorticity ω = ∇×u (3). Needed only by lift (eq. 16) and hydrodynamic torque (eq. 36).
    Vorticity = 2,
    /// Material acceleration Du/Dt (3). Needed only by added mass (eq. 21).
    MaterialAcceleration = 3,
    /// Particle volume fraction φ (1), eq. 4.
    VolumeFraction = 4,
    /// Particle → fluid force per unit volume f_pf (3), eq. 44.
    FeedbackForce = 5,
}

impl Field {
    pub const ALL: [Field; 6] = [
        Field::Velocity,
        Field::PressureGradient,
        Field::Vorticity,
        Field::MaterialAcceleration,
        Field::VolumeFraction,
        Field::FeedbackForce,
    ];

    pub const fn components(self) -> usize {
        match self {
            Field::VolumeFraction => 1,
            _ => 3,
        }
    }

    pub const fn name(self) -> &'static str {
        match self {
            Field::Velocity => "u",
            Field::PressureGradient => "grad_p",
            Field::Vorticity => "omega",
            Field::MaterialAcceleration => "du_dt",
            Field::VolumeFraction => "phi",
            Field::FeedbackForce => "f_pf",
        }
    }

    /// The field of a [`name`](Self::name).
    pub fn from_name(name: &str) -> Option<Field> {
        Field::ALL.into_iter().find(|f| f.name() == name)
    }

    pub const fn bit(self) -> u32 {
        1 << (self as u32)
    }
}

/// A set of fields, as a bit mask (travels in every message header).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FieldMask(pub u32);

impl FieldMask {
    pub const EMPTY: FieldMask = FieldMask(0);

    pub fn of(fields: &[Field]) -> Self {
        FieldMask(fields.iter().fold(0, |m, f| m | f.bit()))
    }
    pub fn contains(self, f: Field) -> bool {
        self.0 & f.bit() != 0
    }
    pub fn with(self, f: Field) -> Self {
        FieldMask(self.0 | f.bit())
    }
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    pub fn fields(self) -> impl Iterator<Item = Field> {
        Field::ALL.into_iter().filter(move |f| self.contains(*f))
    }
    /// Number of scalar components carried.
    pub fn components(self) -> usize {
        self.fields().map(Field::components).sum()
    }
    /// Offset (in components) of field `f` within a payload of this mask.
    pub fn offset(self, f: Field) -> Option<usize> {
        self.contains(f).then(|| self.fields().take_while(|g| *g != f).map(Field::components).sum())
    }
}

impl fmt::Debug for FieldMask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<_> = self.fields().map(Field::name).collect();
        write!(f, "{{{}}}", names.join(","))
    }
}

/// Fields at the coupling nodes: `data.len() == mask.components() * n_nodes`.
///
/// Generic over the storage so that the same accessors serve an owned buffer (`Vec<f64>`),
/// a borrowed shared-memory sample (`&[f64]`) and a loaned one (`&mut [f64]`).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeFields<S = Vec<f64>> {
    pub mask: FieldMask,
    pub n_nodes: usize,
    pub data: S,
}

/// A borrowed view, e.g. of a received sample.
pub type FieldsRef<'a> = NodeFields<&'a [f64]>;
/// A mutable view, e.g. of a loaned sample.
pub type FieldsMut<'a> = NodeFields<&'a mut [f64]>;

impl NodeFields<Vec<f64>> {
    pub fn zeros(mask: FieldMask, n_nodes: usize) -> Self {
        Self { mask, n_nodes, data: vec![0.0; mask.components() * n_nodes] }
    }

    pub fn as_ref(&self) -> FieldsRef<'_> {
        NodeFields { mask: self.mask, n_nodes: self.n_nodes, data: &self.data }
    }

    pub fn as_mut(&mut self) -> FieldsMut<'_> {
        NodeFields { mask: self.mask, n_nodes: self.n_nodes, data: &mut self.data }
    }
}

impl<S: AsRef<[f64]>> NodeFields<S> {
    /// Wraps a payload, checking its length.
    pub fn wrap(mask: FieldMask, n_nodes: usize, data: S) -> Result<Self, crate::ParamError> {
        let need = mask.components() * n_nodes;
        let len = data.as_ref().len();
        if len != need {
            return Err(crate::ParamError::new("payload.len", len, format!("exactly {need} for {mask:?}")));
        }
        Ok(Self { mask, n_nodes, data })
    }

    fn range(&self, f: Field, c: usize, count: usize) -> Option<std::ops::Range<usize>> {
        let o = self.mask.offset(f)? + c;
        Some(o * self.n_nodes..(o + count) * self.n_nodes)
    }

    /// Component `c` of field `f`, or `None` if the mask does not carry `f`.
    pub fn component(&self, f: Field, c: usize) -> Option<&[f64]> {
        assert!(c < f.components(), "component {c} of {}", f.name());
        self.range(f, c, 1).map(|r| &self.data.as_ref()[r])
    }

    /// All components of field `f`, contiguous (`components * n_nodes` values).
    pub fn field(&self, f: Field) -> Option<&[f64]> {
        self.range(f, 0, f.components()).map(|r| &self.data.as_ref()[r])
    }

    /// First non-finite value: `(field, component, node)`.
    pub fn first_non_finite(&self) -> Option<(Field, usize, usize)> {
        let i = self.data.as_ref().iter().position(|v| !v.is_finite())?;
        let (comp, node) = (i / self.n_nodes, i % self.n_nodes);
        let mut left = comp;
        for f in self.mask.fields() {
            if left < f.components() {
                return Some((f, left, node));
            }
            left -= f.components();
        }
        unreachable!("index within data")
    }
}

impl<S: AsRef<[f64]> + AsMut<[f64]>> NodeFields<S> {
    pub fn component_mut(&mut self, f: Field, c: usize) -> Option<&mut [f64]> {
        assert!(c < f.components(), "component {c} of {}", f.name());
        let r = self.range(f, c, 1)?;
        Some(&mut self.data.as_mut()[r])
    }

    pub fn field_mut(&mut self, f: Field) -> Option<&mut [f64]> {
        let r = self.range(f, 0, f.components())?;
        Some(&mut self.data.as_mut()[r])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_follow_bit_order() {
        let m = FieldMask::of(&[Field::Vorticity, Field::Velocity]);
        assert_eq!(m.components(), 6);
        assert_eq!(m.offset(Field::Velocity), Some(0));
        assert_eq!(m.offset(Field::Vorticity), Some(3));
        assert_eq!(m.offset(Field::PressureGradient), None);
        let mut f = NodeFields::zeros(m, 10);
        f.component_mut(Field::Vorticity, 2).unwrap()[7] = f64::NAN;
        assert_eq!(f.first_non_finite(), Some((Field::Vorticity, 2, 7)));
        assert_eq!(format!("{m:?}"), "{u,omega}");
    }
}
