//! End-to-end: `precritic perf fleet` at a small scale and with latencies cut a hundredfold — the
//! real binary drives OSWorld and AndroidWorld episodes (UI-TARS-1.5 agent, OS-Oracle critic)
//! against its loopback servers in a child process. What is checked is the plumbing, never a
//! speed: every episode ran without error, only the real server's routes were called (the command
//! fails otherwise), steps were counted, the figures are the ones the README table prints.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use util::Sandbox;

#[test]
fn the_fleet_benchmark_runs_end_to_end_at_a_small_scale() {
    let sb = Sandbox::new();
    let ran = sb.run(&["perf", "fleet", "--concurrent", "2,6", "--seconds", "4", "--latency-scale", "0.01", "--json"]).expect_code(0);
    let report: serde_json::Value = serde_json::from_str(&ran.stdout).unwrap_or_else(|e| panic!("{e}: {}", ran.stdout));
    let rows = report["rows"].as_array().unwrap();
    assert_eq!(rows.iter().map(|r| r["concurrent"].as_u64().unwrap()).collect::<Vec<_>>(), vec![2, 6]);
    for r in rows {
        assert_eq!(r["errored"], 0, "{r}");
        assert!(r["steps"].as_u64().unwrap() > 0, "{r}");
        assert!(r["steps_per_s"].as_f64().unwrap() > 0.0 && r["ideal_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["littles_law_steps_per_s"].as_f64().unwrap() > 0.0 && r["littles_law_share_of_ideal"].as_f64().is_some(), "{r}");
        assert!(r["cpu_ms_per_step"].as_f64().unwrap() > 0.0 && r["rss_peak_mb"].as_f64().unwrap() > 1.0, "{r}");
        // Every screenshot is stored: a full-size PNG per step at least.
        assert!(r["bytes_per_step"].as_f64().unwrap() > 100_000.0, "{r}");
        // The critic's client prepares every screenshot (decode, resize, JPEG): those stages count.
        let stages = r["cpu_ms_per_step_by_stage"].as_array().unwrap();
        let ms =
            |name: &str| stages.iter().find(|s| s["stage"] == name).and_then(|s| s["ms_per_step"].as_f64()).unwrap_or_else(|| panic!("no stage {name} in {r}"));
        for stage in ["screenshot_decode", "screenshot_resize", "screenshot_encode", "request_json", "journal"] {
            assert!(ms(stage) > 0.0, "{stage}: {r}");
        }
        assert!(ms("other").is_finite(), "{r}");
        // RSS and sockets over the run, a point a tenth, in time order, with the steps done by then.
        let timeline = r["timeline"].as_array().unwrap();
        assert_eq!(timeline.len(), 10, "{r}");
        let at: Vec<f64> = timeline.iter().map(|p| p["at_s"].as_f64().unwrap()).collect();
        assert!(at.windows(2).all(|w| w[0] <= w[1]) && at[9] <= 4.0 + 1.0, "{at:?}");
        assert!(timeline.iter().all(|p| p["rss_mb"].as_f64().unwrap() > 1.0 && p["sockets"].as_u64().is_some()), "{r}");
        assert!(timeline[9]["steps"].as_u64().unwrap() <= r["steps"].as_u64().unwrap(), "{r}");
    }
    let steps: u64 = rows.iter().map(|r| r["steps"].as_u64().unwrap()).sum();
    // One screenshot per step plus the first of each episode; one action per step.
    assert!(report["screenshots_served"].as_u64().unwrap() >= steps, "{report}");
    assert!(report["actions_executed"].as_u64().unwrap() >= steps - 8, "{report}");
}

#[test]
fn the_fleet_benchmark_drives_androidworld_phones_end_to_end() {
    let sb = Sandbox::new();
    let args = ["perf", "fleet", "--env", "androidworld", "--concurrent", "2", "--seconds", "5", "--latency-scale", "0.01", "--json"];
    let ran = sb.run(&args).expect_code(0);
    let report: serde_json::Value = serde_json::from_str(&ran.stdout).unwrap_or_else(|e| panic!("{e}: {}", ran.stdout));
    assert_eq!(report["env"], "androidworld");
    let r = &report["rows"][0];
    assert_eq!(r["errored"], 0, "{r}");
    let steps = r["steps"].as_u64().unwrap();
    assert!(steps > 0, "{r}");
    // Each step's phone frame came as nested pixel lists and is stored as a PNG.
    assert!(r["bytes_per_step"].as_f64().unwrap() > 20_000.0, "{r}");
    let stages = r["cpu_ms_per_step_by_stage"].as_array().unwrap();
    let ms =
        |name: &str| stages.iter().find(|s| s["stage"] == name).and_then(|s| s["ms_per_step"].as_f64()).unwrap_or_else(|| panic!("no stage {name} in {r}"));
    for stage in ["screenshot_decode", "screenshot_encode", "request_json", "journal"] {
        assert!(ms(stage) > 0.0, "{stage}: {r}");
    }
    assert!(report["screenshots_served"].as_u64().unwrap() >= steps, "{report}");
    assert!(report["actions_executed"].as_u64().unwrap() + 2 >= steps, "{report}");
}
