//! End-to-end: `precritic run` on the simulator, through the real binary.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod util;

use util::{group, journal, outcomes, read_json, Sandbox};

const SMALL: &[&str] = &["run", "--tasks", "contacts.*,files.rename,shop.add_to_cart,settings.toggle", "--seeds", "2", "-q"];

fn args<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    SMALL.iter().copied().chain(extra.iter().copied()).collect()
}

#[test]
fn a_run_writes_a_complete_run_directory() {
    let sb = Sandbox::new();
    let out = sb.run(&args(&["--run-dir", "r"])).expect_code(0);
    assert!(out.stdout.contains("| critic | episodes | success |"), "{}", out.stdout);
    assert!(out.stdout.contains("oracle (privileged)"));
    let r = sb.path("r");
    for f in ["manifest.json", "journal.jsonl", "report.md", "report.csv", "report.json"] {
        assert!(r.join(f).exists(), "{f} written");
    }
    let manifest = read_json(&r.join("manifest.json"));
    assert_eq!(manifest["format"], "precritic-run");
    assert_eq!(manifest["critics"].as_array().unwrap().len(), 3);
    assert_eq!(manifest["critics"][2]["privilege"], "step_labels");
    assert!(manifest["invocations"][0]["git_revision"].as_str().is_some_and(|s| !s.is_empty()));
    let report = read_json(&r.join("report.json"));
    assert_eq!(report["run"]["cells"], 8 * 2 * 3);
    assert_eq!(report["run"]["finished"], 48);
    assert_eq!(group(&report, "oracle")["critic_privileged"], true);
    assert_eq!(group(&report, "rules")["critic_privileged"], false);
    let vs = &group(&report, "rules")["vs_baseline"];
    assert_eq!(vs["baseline"], "none");
    assert_eq!(vs["pairs"], 16);
    // Every journaled observation's screenshot is stored as a scene or an image.
    for ev in journal(&r).iter().filter(|e| e["event"] == "observation") {
        let id = ev["screenshot"]["id"].as_str().unwrap();
        assert!(r.join("scenes").join(format!("{id}.json")).exists() || r.join("images").join(format!("{id}.png")).exists(), "screenshot {id} stored");
    }
    let csv = std::fs::read_to_string(r.join("report.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "header + one row per critic");
}

#[test]
fn same_seeds_give_the_same_results_whatever_the_concurrency() {
    let sb = Sandbox::new();
    sb.run(&args(&["--run-dir", "a", "--jobs", "1"])).expect_code(0);
    sb.run(&args(&["--run-dir", "b", "--jobs", "2"])).expect_code(0);
    let a = read_json(&sb.path("a/report.json"));
    let b = read_json(&sb.path("b/report.json"));
    assert_eq!(outcomes(&a), outcomes(&b));
    assert_eq!(a["groups"].as_array().unwrap().len(), b["groups"].as_array().unwrap().len());
    // A different seed changes the variations.
    sb.run(&["run", "--tasks", "contacts.*,files.rename,shop.add_to_cart,settings.toggle", "--seeds", "5..7", "-q", "--run-dir", "c"]).expect_code(0);
    let c = read_json(&sb.path("c/report.json"));
    let instructions = |r: &serde_json::Value| {
        r["cells"].as_array().unwrap().iter().map(|c| c["instruction"].as_str().unwrap().to_string()).collect::<std::collections::BTreeSet<_>>()
    };
    assert_ne!(instructions(&a), instructions(&c));
}

#[test]
fn every_error_type_is_injected_and_caught_by_the_oracle_and_rules_catches_of_and_iel() {
    let sb = Sandbox::new();
    sb.run(&["run", "--seeds", "2", "--critics", "none,rules,oracle", "-q", "--run-dir", "r"]).expect_code(0);
    let report = read_json(&sb.path("r/report.json"));
    for code in ["OF", "IESR", "MTT", "IEL"] {
        let none = &group(&report, "none")["online"]["by_error"][code];
        assert!(none["proposals"].as_u64().unwrap() > 5, "the scripted agent injects {code}: {none}");
        assert_eq!(none["rejected"], 0);
        let oracle = &group(&report, "oracle")["online"]["by_error"][code];
        let n = oracle["proposals"].as_u64().unwrap();
        assert!(n > 0 && oracle["rejected"].as_u64() == Some(n), "the oracle rejects every {code}: {oracle}");
    }
    let rules = &group(&report, "rules")["online"];
    let recall = |code: &str| {
        let c = &rules["by_error"][code];
        c["rejected"].as_f64().unwrap() / c["proposals"].as_f64().unwrap()
    };
    assert!(recall("OF") > 0.9, "rules catches the OF cases it claims: {}", rules["by_error"]["OF"]);
    assert!(recall("IEL") > 0.1, "rules catches edge-miss IEL cases: {}", rules["by_error"]["IEL"]);
    assert!(rules["precision"].as_f64().unwrap() > 0.9, "rules rarely rejects good actions: {rules}");
    // The paper's central comparison: the oracle lifts success well above no critic.
    let none = group(&report, "none")["success_rate"].as_f64().unwrap();
    let oracle = group(&report, "oracle")["success_rate"].as_f64().unwrap();
    assert!((0.2..0.55).contains(&none), "baseline success {none}");
    assert!(oracle > none + 0.3, "oracle {oracle} vs none {none}");
    assert!(group(&report, "oracle")["vs_baseline"]["mcnemar_p"].as_f64().unwrap() < 0.001);
}

#[test]
fn report_rerenders_from_the_directory_alone_and_render_makes_pngs() {
    let sb = Sandbox::new();
    sb.run(&["run", "--tasks", "clock.timer,travel.book_cheapest", "--seeds", "1", "-q", "--run-dir", "r"]).expect_code(0);
    let before = std::fs::read_to_string(sb.path("r/report.json")).unwrap();
    for f in ["report.json", "report.md", "report.csv"] {
        std::fs::remove_file(sb.path("r").join(f)).unwrap();
    }
    let out = sb.run(&["report", "r"]).expect_code(0);
    assert!(out.stdout.contains("# precritic run report"));
    assert_eq!(std::fs::read_to_string(sb.path("r/report.json")).unwrap(), before, "the report is a pure function of the run directory");
    let json = sb.run(&["report", "r", "--json"]).expect_code(0);
    assert!(serde_json::from_str::<serde_json::Value>(&json.stdout).is_ok());

    let scenes = std::fs::read_dir(sb.path("r/scenes")).unwrap().count();
    assert!(scenes > 5);
    sb.run(&["render", "r", "-q"]).expect_code(0);
    let pngs: Vec<_> = std::fs::read_dir(sb.path("r/images")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(pngs.len(), scenes, "every scene rendered");
    let bytes = std::fs::read(&pngs[0]).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
}

#[test]
fn listings() {
    let sb = Sandbox::new();
    let out = sb.run(&["tasks"]).expect_code(0);
    assert!(out.stdout.contains("contacts.add") && out.stdout.contains("41 tasks"), "{}", out.stdout);
    let json = sb.run(&["tasks", "--json", "--platform", "web"]).expect_code(0);
    let tasks: serde_json::Value = serde_json::from_str(&json.stdout).unwrap();
    let tasks = tasks.as_array().unwrap();
    assert!(tasks.len() >= 5 && tasks.iter().all(|t| t["platform"] == "web"), "{tasks:?}");
    let out = sb.run(&["components"]).expect_code(0);
    assert!(out.stdout.contains("oracle") && out.stdout.contains("scripted"));
}

/// The agent's randomness depends on (agent, task, seed, step, attempt), never on the critic: the
/// cells of one (task, seed) under different critics judge identical proposals until a critic
/// first rejects one (common random numbers, the premise of the paired comparison).
#[test]
fn critics_of_one_task_and_seed_see_the_same_proposals_until_they_diverge() {
    use std::collections::BTreeMap;
    let sb = Sandbox::new();
    let agent = "scripted(of=0.25, iesr=0.2, mtt=0.2, iel=0.25)";
    sb.run(&[
        "run",
        "--tasks",
        "settings.*,contacts.*,files.*,clock.*",
        "--seeds",
        "0..6",
        "--agent",
        agent,
        "--critics",
        "none,rules,oracle",
        "-q",
        "--run-dir",
        "r",
    ])
    .expect_code(0);
    // Per (task, seed, critic): per step, (attempt-1 proposal, whether any attempt was rejected).
    type Steps = BTreeMap<u64, (String, bool)>;
    let mut cells: BTreeMap<(String, u64, String), Steps> = BTreeMap::new();
    let mut instruction: BTreeMap<(String, u64), String> = BTreeMap::new();
    for ev in journal(&sb.path("r")) {
        let key = (ev["cell"]["task"].as_str().unwrap().to_string(), ev["cell"]["seed"].as_u64().unwrap(), ev["cell"]["critic"].as_str().unwrap().to_string());
        match ev["event"].as_str().unwrap() {
            "attempt" => {
                let steps = cells.entry(key).or_default();
                let entry = steps.entry(ev["step"].as_u64().unwrap()).or_insert_with(|| (String::new(), false));
                if ev["attempt"] == 1 {
                    entry.0 = ev["proposal"]["raw"].as_str().unwrap().to_string();
                }
                entry.1 |= ev["decision"] == "rejected";
            }
            "cell_end" => {
                instruction.insert((key.0, key.1), ev["instruction"].as_str().unwrap().to_string());
            }
            _ => {}
        }
    }
    let (mut compared, mut rejections) = (0, 0);
    let critics = ["none", "rules", "oracle"];
    for (task, seed) in instruction.keys() {
        for (i, a) in critics.iter().enumerate() {
            for b in &critics[i + 1..] {
                let (sa, sb_) = (&cells[&(task.clone(), *seed, a.to_string())], &cells[&(task.clone(), *seed, b.to_string())]);
                for (step, (pa, ra)) in sa {
                    let Some((pb, rb)) = sb_.get(step) else { break };
                    assert_eq!(pa, pb, "{task} seed {seed} step {step}: `{a}` and `{b}` saw different first proposals");
                    compared += 1;
                    if *ra || *rb {
                        rejections += 1;
                        break;
                    }
                }
            }
        }
    }
    assert!(compared > 300 && rejections > 30, "the check had something to compare ({compared} steps, {rejections} divergences)");
    // That the seed itself reaches the agent is checked on a seed-independent world in
    // harness/tests/precritic_loop.rs (`the_agent_seed_depends_on_the_cell_never_on_the_critic`).
}

#[test]
fn report_csv_reads_back_with_a_csv_reader_whatever_the_specs_hold() {
    let sb = Sandbox::new();
    let critic = "vote(rules, none, random:0.3, tie=no)";
    sb.run(&["run", "--tasks", "settings.toggle", "--seeds", "1", "--critics", &format!("none,{critic}"), "-q", "--run-dir", "r"]).expect_code(0);
    let mut reader = csv::Reader::from_path(sb.path("r/report.csv")).unwrap();
    let header = reader.headers().unwrap().clone();
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 2);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(&rows[1][col("critic")], critic, "a spec with commas is one field");
    assert_eq!(&rows[1][col("baseline")], "none");
    assert_eq!(&rows[0][col("baseline")], "", "no baseline: an empty field");
    assert!(rows.iter().all(|r| r.len() == header.len()));
    assert!(header.iter().any(|h| h == "abstained"));
}
