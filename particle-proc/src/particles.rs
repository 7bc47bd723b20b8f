//! Particle state as a structure of arrays: position, velocity, angular velocity, diameter
//! (polydisperse allowed), density ratio, fixed flag; and its binary save/load format.

use crate::error::DemError;
use crate::vec3::V3;

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Particles {
    pub x: Vec<V3>,
    pub v: Vec<V3>,
    pub omega: Vec<V3>,
    pub d: Vec<f64>,
    /// Density ratio β_i = ρ_p/ρ_f of each particle.
    pub beta: Vec<f64>,
    /// Fixed particles (the bottom layer) never move and take no force.
    pub fixed: Vec<bool>,
}

const MAGIC: &[u8; 8] = b"BEDLDEM1";

impl Particles {
    pub fn len(&self) -> usize {
        self.x.len()
    }
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
    pub fn push(&mut self, x: V3, d: f64, beta: f64, fixed: bool) {
        self.x.push(x);
        self.v.push([0.0; 3]);
        self.omega.push([0.0; 3]);
        self.d.push(d);
        self.beta.push(beta);
        self.fixed.push(fixed);
    }
    pub fn n_mobile(&self) -> usize {
        self.fixed.iter().filter(|f| !**f).count()
    }

    /// Bit-exact binary form (little-endian f64): magic, n, then x, v, ω, d, β, fixed.
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.len();
        let mut b = Vec::with_capacity(16 + n * (11 * 8 + 1));
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&(n as u64).to_le_bytes());
        for arr in [&self.x, &self.v, &self.omega] {
            for p in arr.iter() {
                for c in p {
                    b.extend_from_slice(&c.to_le_bytes());
                }
            }
        }
        for arr in [&self.d, &self.beta] {
            for c in arr.iter() {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend(self.fixed.iter().map(|f| *f as u8));
        b
    }

    /// Inverse of [`to_bytes`](Self::to_bytes); returns the rest of the buffer.
    pub fn from_bytes(b: &[u8]) -> Result<(Self, &[u8]), DemError> {
        let bad = |m: &str| DemError::Data(m.to_string());
        if b.len() < 16 || &b[..8] != MAGIC {
            return Err(bad("not a bedload particle file (magic)"));
        }
        let n = u64::from_le_bytes(b[8..16].try_into().unwrap()) as usize;
        let need = n.checked_mul(11 * 8 + 1).and_then(|v| v.checked_add(16)).ok_or_else(|| bad("count overflows"))?;
        if b.len() < need {
            return Err(bad(&format!("{} bytes for {n} particles, need {need}", b.len())));
        }
        let mut at = 16;
        let mut f = || {
            let v = f64::from_le_bytes(b[at..at + 8].try_into().unwrap());
            at += 8;
            v
        };
        let mut p = Particles::default();
        for arr in [&mut p.x, &mut p.v, &mut p.omega] {
            *arr = (0..n).map(|_| [f(), f(), f()]).collect();
        }
        p.d = (0..n).map(|_| f()).collect();
        p.beta = (0..n).map(|_| f()).collect();
        let at = 16 + n * 88;
        p.fixed = b[at..at + n].iter().map(|v| *v != 0).collect();
        Ok((p, &b[at + n..]))
    }

    pub fn save(&self, path: &std::path::Path) -> Result<(), DemError> {
        std::fs::write(path, self.to_bytes()).map_err(|e| DemError::Data(format!("{}: {e}", path.display())))
    }
    pub fn load(path: &std::path::Path) -> Result<Self, DemError> {
        let b = std::fs::read(path).map_err(|e| DemError::Data(format!("{}: {e}", path.display())))?;
        Ok(Self::from_bytes(&b)?.0)
    }
}
