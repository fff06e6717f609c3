//! Where a radial run blows up: every K ticks (default 100), the largest |u| and |v| and the
//! mean virtual point. `cargo run --release -p swarmseg-world --example diverge -- SCENARIO [K]`
//! (docs/results.md, Fig. 5.19).
use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::Sim;
fn main() {
    let p = std::env::args().nth(1).unwrap();
    let every: u64 = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(100);
    let f = ScenarioFile::load(std::path::Path::new(&p)).unwrap();
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(f.validate().unwrap());
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
        let k = sim.engine.tick();
        if k % every == 0 {
            let umax = sim
                .engine
                .actions_mut()
                .iter()
                .map(|a| a.accel.norm())
                .fold(0.0f64, f64::max);
            let vmax = sim
                .engine
                .states()
                .iter()
                .map(|s| s.velocity.norm())
                .fold(0.0f64, f64::max);
            let zs: Vec<_> = sim
                .engine
                .actions_mut()
                .iter()
                .map(|a| a.virtual_point.unwrap())
                .collect();
            let c = zs.iter().fold(swarmseg_core::Vec3::zeros(), |a, b| a + b) / zs.len() as f64;
            println!(
                "{k} umax {umax:.3e} vmax {vmax:.3} zc ({:.2},{:.2}) err {:.3}",
                c.x,
                c.y,
                sim.engine.last_metrics().unwrap().segregation.value()
            );
        }
    }
}
