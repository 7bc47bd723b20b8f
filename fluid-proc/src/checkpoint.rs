//! Bit-exact checkpoints of the solver state (docs/design.md, "Determinism, checkpoints"):
//! every f64 of [`State`] is stored as its little-endian bytes, so restore + continue ≡
//! the uninterrupted run, BDF/EXT history included.

use crate::error::FluidError;
use crate::solver::{FluidSolver, State, Vec3};

const MAGIC: &[u8; 8] = b"BLSEM001";

struct Writer(Vec<u8>);
impl Writer {
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn vec3(&mut self, v: &Vec3) {
        v.iter().for_each(|c| self.f64s(c));
    }
}

struct Reader<'a>(&'a [u8]);
impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], FluidError> {
        if self.0.len() < n {
            return Err(FluidError::Checkpoint(format!("truncated: {} bytes missing", n - self.0.len())));
        }
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        Ok(a)
    }
    fn u64(&mut self) -> Result<u64, FluidError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn f64s(&mut self, expect: Option<usize>) -> Result<Vec<f64>, FluidError> {
        let n = self.u64()? as usize;
        if let Some(e) = expect
            && n != e
        {
            return Err(FluidError::Checkpoint(format!("array of {n} values where the mesh has {e}")));
        }
        let b = self.take(n.checked_mul(8).ok_or_else(|| FluidError::Checkpoint("bad length".into()))?)?;
        Ok(b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
    }
    fn vec3(&mut self, n: usize) -> Result<Vec3, FluidError> {
        Ok([self.f64s(Some(n))?, self.f64s(Some(n))?, self.f64s(Some(n))?])
    }
}

impl FluidSolver {
    /// The state as bytes.
    pub fn checkpoint(&self) -> Vec<u8> {
        let st = &self.state;
        let mut w = Writer(MAGIC.to_vec());
        for d in self.ops.mesh.dims() {
            w.u64(d as u64);
        }
        w.u64(self.cfg.params.bdf_order as u64);
        w.u64(st.step);
        w.f64s(&[st.t]);
        w.f64s(&st.g_eff);
        w.vec3(&st.u);
        w.f64s(&st.p);
        w.f64s(&st.t_hist);
        for list in [&st.u_hist, &st.conv_hist] {
            w.u64(list.len() as u64);
            list.iter().for_each(|v| w.vec3(v));
        }
        w.u64(st.phi_hist.len() as u64);
        st.phi_hist.iter().for_each(|v| w.f64s(v));
        w.f64s(&st.chi);
        w.0
    }

    /// Restore a state written by [`checkpoint`](Self::checkpoint) of a solver with the
    /// same mesh and BDF order.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), FluidError> {
        let mut r = Reader(bytes);
        if r.take(8)? != MAGIC {
            return Err(FluidError::Checkpoint("not a bedload SEM checkpoint (bad magic)".into()));
        }
        let dims = [r.u64()? as usize, r.u64()? as usize, r.u64()? as usize];
        if dims != self.ops.mesh.dims() {
            return Err(FluidError::Checkpoint(format!(
                "mesh {dims:?} differs from this solver's {:?}",
                self.ops.mesh.dims()
            )));
        }
        let k = r.u64()? as usize;
        if k != self.cfg.params.bdf_order {
            return Err(FluidError::Checkpoint(format!(
                "BDF order {k} differs from fluid.bdf_order = {}",
                self.cfg.params.bdf_order
            )));
        }
        let n = self.n();
        let step = r.u64()?;
        let t = r.f64s(Some(1))?[0];
        let g = r.f64s(Some(3))?;
        let u = r.vec3(n)?;
        let p = r.f64s(Some(self.n_pressure()))?;
        let t_hist = r.f64s(None)?;
        let mut lists = Vec::new();
        for _ in 0..2 {
            let len = r.u64()? as usize;
            if len >= k.max(1) {
                return Err(FluidError::Checkpoint(format!("history of {len} fields for BDF{k}")));
            }
            lists.push((0..len).map(|_| r.vec3(n)).collect::<Result<Vec<_>, _>>()?);
        }
        let len = r.u64()? as usize;
        if len > k {
            return Err(FluidError::Checkpoint(format!("phi history of {len} fields for BDF{k}")));
        }
        let phi_hist = (0..len).map(|_| r.f64s(Some(n))).collect::<Result<Vec<_>, _>>()?;
        // χ (State::chi): absent in checkpoints written before it existed, which restore as
        // a zero χ (the first coupled step sets it)
        let chi = if r.0.is_empty() { vec![] } else { r.f64s(None)? };
        if !(chi.is_empty() || chi.len() == n) {
            return Err(FluidError::Checkpoint(format!("χ of {} values where the mesh has {n}", chi.len())));
        }
        if !r.0.is_empty() {
            return Err(FluidError::Checkpoint(format!("{} trailing bytes", r.0.len())));
        }
        let conv_hist = lists.pop().expect("two lists");
        let u_hist = lists.pop().expect("two lists");
        if t_hist.len() != u_hist.len() || conv_hist.len() != u_hist.len() {
            return Err(FluidError::Checkpoint("inconsistent history lengths".into()));
        }
        self.state = State { step, t, u, p, u_hist, conv_hist, t_hist, phi_hist, chi, g_eff: [g[0], g[1], g[2]] };
        Ok(())
    }
}
