use swarmseg_world::scenario::ScenarioFile;
use swarmseg_world::sim::Sim;
fn main() {
    let p = std::env::args().nth(1).unwrap();
    let f = ScenarioFile::load(std::path::Path::new(&p)).unwrap();
    let mut sim = Sim::<swarmseg_control::radial::Radial>::new(f.validate().unwrap());
    while !sim.engine.is_done() {
        sim.step(None).unwrap();
        let k = sim.engine.tick();
        if k % 5000 == 0 {
            let acts = sim.engine.actions_mut();
            let zs: Vec<_> = acts.iter().map(|a| a.virtual_point.unwrap()).collect();
            let c = zs.iter().fold(swarmseg_core::Vec3::zeros(), |a, b| a + b) / zs.len() as f64;
            let spread = zs.iter().map(|z| (z - c).norm()).fold(0.0f64, f64::max);
            let lv: Vec<String> = acts
                .iter()
                .map(|a| format!("{:.0}", a.columns[0] / 2.4))
                .collect();
            println!(
                "{k} centre ({:.2},{:.2}) max|z-c| {:.3} err {:.4} levels {}",
                c.x,
                c.y,
                spread,
                sim.engine.last_metrics().unwrap().segregation.value(),
                lv.join("")
            );
        }
    }
}
