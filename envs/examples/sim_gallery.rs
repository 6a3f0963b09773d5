//! Render the screens an expert sees while solving simulator tasks, to look at them.
//!
//! `cargo run -p precritic-envs --example sim_gallery -- OUT_DIR [TASK_PREFIX] [SEED]`
//! writes `OUT_DIR/<task>-s<seed>-<step>.png` for every step of every matching task.

use envs::sim::{SimEnvironment, SimProvider};
use harness::{Environment, EnvironmentProvider};

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().ok_or("usage: sim_gallery OUT_DIR [TASK_PREFIX] [SEED]")?);
    let prefix = args.next().unwrap_or_default();
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(0);
    std::fs::create_dir_all(&out)?;
    for task in SimProvider.tasks().into_iter().filter(|t| t.id.starts_with(&prefix)) {
        let mut env = SimEnvironment::default();
        let mut obs = env.reset(&task, seed).await?;
        println!("{}: {}", task.id, obs.instruction);
        for step in 0..task.max_steps.unwrap_or(15) {
            let path = out.join(format!("{}-s{seed}-{step:02}.png", task.id));
            std::fs::write(&path, &*obs.screenshot.png()?)?;
            let Some(action) = env.expert_action() else { break };
            println!("  {step:2} {action}");
            let t = env.step(&action).await?;
            obs = t.observation;
            if action.is_terminate() {
                break;
            }
        }
    }
    Ok(())
}
