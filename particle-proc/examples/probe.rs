use particle_proc::*;
fn main() {
    let mut p = ParticleParams::default();
    p.model.preset = "dry".into();
    p.model.coupling = "dry".into();
    p.model.body = Some(false);
    let args: Vec<String> = std::env::args().collect();
    let e: f64 = args[1].parse().unwrap();
    let frac: f64 = args[2].parse().unwrap();
    let fric: bool = args[3] == "1";
    p.collision.e_n = e;
    if !fric {
        p.model.tangential = Some(false);
        p.model.rotation = Some(false);
    }
    let d = p.physics.d_p;
    let nper = 8;
    let a = d * frac;
    let l = nper as f64 * a;
    (p.bed.lx, p.bed.ly, p.bed.lz, p.bed.n_particles) = (l, l, l + 0.2 * d, Some(0));
    let cfg = p.validate().unwrap();
    let mut parts = Particles::default();
    let mut rng = bedgen::Rng::new(1);
    for k in 0..nper {
        for j in 0..nper {
            for i in 0..nper {
                parts.push(
                    [
                        (i as f64 + 0.5) * a + rng.range(-0.01, 0.01) * d,
                        (j as f64 + 0.5) * a + rng.range(-0.01, 0.01) * d,
                        (k as f64 + 0.5) * a + 0.1 * d,
                    ],
                    d,
                    cfg.beta,
                    false,
                );
            }
        }
    }
    let mut dem = Dem::new(cfg, parts).unwrap();
    let dt = dem.cfg.dt;
    for s in 0..=40000 {
        if s % 4000 == 0 {
            let pe = dem.contact_energy();
            let ke = dem.kinetic_energy();
            println!("t={:.4} ke={:.4e} pe={:.4e} tot={:.6e} c={}", dem.time, ke, pe, ke + pe, dem.stats.contacts);
        }
        dem.step(dt, &FluidSource::None).unwrap();
    }
}
