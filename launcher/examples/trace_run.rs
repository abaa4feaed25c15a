//! Prints every question and the final vertices of one in-process run.
//!
//! `cargo run --release -p irle-launcher --example trace_run -- walker w1`
use irle_launcher::experiment;
use irle_launcher::experiment::Learning;
use irle_simulator::Building;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let building = Building::embedded_default()?;
    let robot = building
        .robots()
        .iter()
        .position(|(id, _)| id.as_str() == args[1])
        .ok_or("robot")?;
    let objective = building
        .objectives()
        .iter()
        .position(|(id, _)| id.as_str() == args[2])
        .ok_or("objective")?;
    let learning = Learning::of(irle_learner::Strategy::Paper);
    let report = experiment::learn_in_process(&building, robot, objective, &learning)?;
    for q in &report.queries {
        println!(
            "it {} {:?} vs {:?}: mu {:?} vs {:?} -> {}",
            q.iteration, q.first_weights, q.second_weights, q.first_mu, q.second_mu, q.verdict
        );
    }
    for v in &report.vertices {
        println!("vertex {:?}", v.as_slice());
    }
    println!(
        "iterations {} pair visits {} identical {}",
        report.iterations, report.pair_visits, report.identical_pairs
    );
    Ok(())
}
