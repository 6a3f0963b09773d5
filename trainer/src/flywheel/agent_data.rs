//! The agent's training files for kept steps and preference pairs.
//!
//! Layout of the output directory:
//! - `images/<screenshot id>.png`: every screenshot a sample shows, rendered once;
//! - `<judge>/<policy>/llamafactory.jsonl` (LLaMA-Factory ShareGPT: `conversations`, `system`,
//!   `images`) and `swift.jsonl` (ms-swift `messages` + `images`), each kept step `--repeat` times;
//!   `llamafactory_sft.yaml`, a LLaMA-Factory config for it;
//! - `<judge>/pairs_llamafactory.jsonl` (LLaMA-Factory's pairwise ShareGPT: the conversation up
//!   to the step, `chosen` and `rejected` answers) and `llamafactory_dpo.yaml`;
//! - `dataset_info.json` naming every file (`flywheel_<judge>_<policy>`, `flywheel_<judge>_pairs`);
//! - `report.json` / `report.md`.
//!
//! Conversations come from a [`PromptFormat`] — the agents' own builders, in the binary. Two
//! adaptations LLaMA-Factory and ms-swift need, and nothing else: consecutive turns of one role
//! (UI-TARS sends the prompt and the first screenshot as two user messages, and responses older
//! than its screenshot window as consecutive assistant messages) are joined with a newline, since
//! both engines require user and assistant turns to alternate; images become `<image>` markers
//! in place. Only the last answer is trained (`mask_history: true` in the config), and pairs answer
//! the step's original prompt — the regeneration feedback the agent saw is not part of it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use harness::geometry::ResizeParams;
use harness::model::Role;
use harness::rundir::{RunDir, SceneRenderers};
use harness::ScreenshotRef;
use rayon::prelude::*;
use serde_json::{json, Value};

use super::policy::{pairs, Policy};
use super::report::{measure, FilterReport};
use super::{FlywheelError, Judge, JudgedAttempt, JudgedEpisode};

/// A conversation before its answer: turns in order (text with `<image>` markers) and the image
/// files the markers stand for, in order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ChatSample {
    /// (role, text) in order.
    pub turns: Vec<(Role, String)>,
    /// Image paths relative to the output directory, one per `<image>`.
    pub images: Vec<String>,
}

/// Where an image of a sample is stored: the path relative to the output directory.
pub type ImageNamer<'a> = dyn FnMut(&ScreenshotRef) -> String + 'a;

/// An agent's prompt format for training: its online conversation for a step, and its answer for
/// an action.
pub trait PromptFormat: Sync {
    /// `ui-tars` or `qwen2.5-vl`.
    fn name(&self) -> &str;
    /// The conversation the agent would be sent at step `i` of `ep` (no regeneration feedback).
    fn prompt(&self, ep: &JudgedEpisode, i: usize, image: &mut ImageNamer<'_>) -> Result<ChatSample, FlywheelError>;
    /// The answer the agent gives for `attempt` at step `i`.
    fn answer(&self, ep: &JudgedEpisode, i: usize, attempt: &JudgedAttempt) -> Result<String, FlywheelError>;
    /// The image bounds its processor resizes to (so training sees what serving sees).
    fn image_bounds(&self) -> ResizeParams;
    /// The base model a config names.
    fn base_model(&self) -> &str;
}

/// Joins consecutive turns of one role; splits off the system prompt.
fn alternate(turns: &[(Role, String)]) -> (Option<String>, Vec<(Role, String)>) {
    let mut system = None;
    let mut out: Vec<(Role, String)> = Vec::new();
    for (role, text) in turns {
        if *role == Role::System && out.is_empty() && system.is_none() {
            system = Some(text.clone());
            continue;
        }
        match out.last_mut() {
            Some((last, t)) if last == role => {
                t.push('\n');
                t.push_str(text);
            }
            _ => out.push((*role, text.clone())),
        }
    }
    (system, out)
}

fn sharegpt_turns(turns: &[(Role, String)]) -> Vec<Value> {
    turns.iter().map(|(r, t)| json!({"from": match r { Role::User => "human", Role::Assistant => "gpt", Role::System => "system" }, "value": t})).collect()
}

fn role_name(r: Role) -> &'static str {
    match r {
        Role::User => "user",
        Role::Assistant => "assistant",
        Role::System => "system",
    }
}

/// The LLaMA-Factory and ms-swift lines of one answered sample.
pub fn sft_lines(sample: &ChatSample, answer: &str) -> Result<(Value, Value), FlywheelError> {
    let mut turns = sample.turns.clone();
    turns.push((Role::Assistant, answer.to_string()));
    let (system, turns) = alternate(&turns);
    if turns.first().map(|t| t.0) != Some(Role::User) {
        return Err(FlywheelError::Usage("a conversation must start with a user turn".into()));
    }
    let mut sharegpt = json!({"conversations": sharegpt_turns(&turns), "images": sample.images});
    let mut messages: Vec<Value> = Vec::new();
    if let Some(s) = &system {
        sharegpt["system"] = json!(s);
        messages.push(json!({"role": "system", "content": s}));
    }
    messages.extend(turns.iter().map(|(r, t)| json!({"role": role_name(*r), "content": t})));
    Ok((sharegpt, json!({"messages": messages, "images": sample.images})))
}

/// LLaMA-Factory's pairwise line: the conversation, then `chosen` and `rejected`.
pub fn pair_line(sample: &ChatSample, chosen: &str, rejected: &str) -> Value {
    let (system, turns) = alternate(&sample.turns);
    let mut v = json!({
        "conversations": sharegpt_turns(&turns),
        "chosen": {"from": "gpt", "value": chosen},
        "rejected": {"from": "gpt", "value": rejected},
        "images": sample.images,
    });
    if let Some(s) = system {
        v["system"] = json!(s);
    }
    v
}

/// The stored path of a screenshot.
pub fn image_path(r: &ScreenshotRef) -> String {
    format!("images/{}.png", harness::spec::slug(&r.id))
}

/// What a flywheel export writes.
#[derive(Debug)]
pub struct ExportOptions<'a> {
    /// The output directory.
    pub out: PathBuf,
    /// The agent prompt format.
    pub format: &'a dyn PromptFormat,
    /// Each kept sample is written this many times.
    pub repeat: usize,
    /// Renders simulator scenes.
    pub renderers: SceneRenderers,
}

impl std::fmt::Debug for dyn PromptFormat + '_ {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PromptFormat({})", self.name())
    }
}

fn write(path: &Path, text: &str) -> Result<(), FlywheelError> {
    harness::rundir::write_file_atomic(path, text.as_bytes(), false)?;
    Ok(())
}

fn jsonl(lines: &[Value]) -> String {
    let mut s = String::new();
    for l in lines {
        s.push_str(&l.to_string());
        s.push('\n');
    }
    s
}

/// Render and store every screenshot `needed` names (by run directory), in parallel; those stored
/// already are kept.
fn store_images(out: &Path, needed: &BTreeMap<String, (PathBuf, ScreenshotRef)>, renderers: SceneRenderers) -> Result<(), FlywheelError> {
    let runs: BTreeSet<&PathBuf> = needed.values().map(|(run, _)| run).collect();
    let mut dirs = BTreeMap::new();
    for run in runs {
        dirs.insert(run.clone(), RunDir::open(run)?.0);
    }
    needed.par_iter().try_for_each(|(rel, (run, shot))| -> Result<(), FlywheelError> {
        let path = out.join(rel);
        if path.is_file() {
            return Ok(());
        }
        let dir = dirs.get(run).ok_or_else(|| FlywheelError::Usage(format!("{}: not opened", run.display())))?;
        let s = dir.load_screenshot(shot, renderers)?;
        let png = s.png().map_err(|m| FlywheelError::Image { what: shot.id.clone(), message: m })?;
        harness::rundir::write_file_atomic(&path, &png, false)?;
        Ok(())
    })
}

/// Filter `episodes` (judged by `judge`) with each of `policies`, and write the files and configs
/// under `opts.out/<judge>/`. Returns one report per policy.
pub fn export(opts: &ExportOptions<'_>, judge: &Judge, policies: &[Policy], episodes: &[JudgedEpisode]) -> Result<Vec<FilterReport>, FlywheelError> {
    let format = opts.format;
    let judge_dir = opts.out.join(judge.slug());
    let mut needed: BTreeMap<String, (PathBuf, ScreenshotRef)> = BTreeMap::new();
    let namer_for = |run: &Path| {
        let run = run.to_path_buf();
        move |r: &ScreenshotRef| -> (String, (PathBuf, ScreenshotRef)) { (image_path(r), (run.clone(), r.clone())) }
    };
    // The preference pairs: one set per judge.
    let mut pair_lines = Vec::new();
    let mut pairs_left_out: BTreeMap<String, usize> = BTreeMap::new();
    for ep in episodes {
        let name = namer_for(&ep.run);
        for p in pairs(ep) {
            let mut seen = Vec::new();
            let step = &ep.steps[p.step];
            let built = (|| -> Result<_, FlywheelError> {
                let sample = format.prompt(ep, p.step, &mut |r: &ScreenshotRef| {
                    let (rel, v) = name(r);
                    seen.push((rel.clone(), v));
                    rel
                })?;
                Ok((sample, format.answer(ep, p.step, &step.executed)?, format.answer(ep, p.step, &step.others[p.rejected])?))
            })();
            let (sample, chosen, rejected) = match built {
                Ok(b) => b,
                Err(FlywheelError::Unrepresentable(why)) => {
                    *pairs_left_out.entry(why).or_insert(0) += 1;
                    continue;
                }
                Err(e) => return Err(e),
            };
            needed.extend(seen);
            let mut line = pair_line(&sample, &chosen, &rejected);
            line["provenance"] = provenance(judge, ep, p.step, &step.executed, Some(&step.others[p.rejected]));
            pair_lines.push(line);
        }
    }
    let mut reports = Vec::new();
    let mut files: Vec<(PathBuf, String)> = Vec::new();
    for policy in policies {
        let selected: Vec<Vec<usize>> = episodes.iter().map(|ep| policy.select(ep)).collect();
        let mut sharegpt = Vec::new();
        let mut swift = Vec::new();
        let mut left_out: BTreeMap<String, usize> = BTreeMap::new();
        for (ep, keep) in episodes.iter().zip(&selected) {
            let name = namer_for(&ep.run);
            for &i in keep {
                let mut seen = Vec::new();
                let step = &ep.steps[i];
                let built = (|| -> Result<_, FlywheelError> {
                    let sample = format.prompt(ep, i, &mut |r: &ScreenshotRef| {
                        let (rel, v) = name(r);
                        seen.push((rel.clone(), v));
                        rel
                    })?;
                    sft_lines(&sample, &format.answer(ep, i, &step.executed)?)
                })();
                let (mut lf, mut sw) = match built {
                    Ok(b) => b,
                    Err(FlywheelError::Unrepresentable(why)) => {
                        *left_out.entry(why).or_insert(0) += 1;
                        continue;
                    }
                    Err(e) => return Err(e),
                };
                needed.extend(seen);
                let prov = provenance(judge, ep, i, &step.executed, None);
                lf["provenance"] = prov.clone();
                sw["provenance"] = prov;
                for _ in 0..opts.repeat.max(1) {
                    sharegpt.push(lf.clone());
                    swift.push(sw.clone());
                }
            }
        }
        let dir = judge_dir.join(harness::spec::slug(&policy.name()));
        let dataset = dataset_name(judge, &policy.name());
        files.push((dir.join("llamafactory.jsonl"), jsonl(&sharegpt)));
        files.push((dir.join("swift.jsonl"), jsonl(&swift)));
        files.push((dir.join("llamafactory_sft.yaml"), sft_config(opts, &dataset, &judge.name(), &policy.name())));
        let mut r = measure(&judge.name(), &policy.name(), episodes, &selected);
        r.samples_written = sharegpt.len();
        r.unrepresentable = left_out;
        r.pairs = pair_lines.len();
        r.pairs_unrepresentable = pairs_left_out.values().sum();
        r.dir = dir.strip_prefix(&opts.out).unwrap_or(&dir).display().to_string();
        reports.push(r);
    }
    files.push((judge_dir.join("pairs_llamafactory.jsonl"), jsonl(&pair_lines)));
    files.push((judge_dir.join("llamafactory_dpo.yaml"), dpo_config(opts, &pairs_dataset_name(judge), &judge.name())));
    // Images first: a file that names an image never exists before the image does.
    store_images(&opts.out, &needed, opts.renderers)?;
    for (path, text) in files {
        write(&path, &text)?;
    }
    Ok(reports)
}

fn provenance(judge: &Judge, ep: &JudgedEpisode, i: usize, chosen: &JudgedAttempt, rejected: Option<&JudgedAttempt>) -> Value {
    let step = &ep.steps[i];
    let mut v = json!({
        "run": ep.run_name,
        "task": ep.cell.task,
        "seed": ep.cell.seed,
        "agent": ep.cell.agent,
        "run_critic": ep.cell.critic,
        "try": ep.try_no,
        "step": step.step,
        "attempt": chosen.attempt,
        "judge": judge.name(),
        "verdict": chosen.verdict,
        "critique": chosen.critique,
        "score": ep.score,
    });
    if let Some(r) = rejected {
        v["rejected_attempt"] = json!(r.attempt);
        v["rejected_critique"] = json!(r.critique);
    }
    v
}

/// `flywheel_<judge>_<policy>`.
pub fn dataset_name(judge: &Judge, policy: &str) -> String {
    format!("flywheel_{}_{}", judge.slug(), harness::spec::slug(policy))
}

/// `flywheel_<judge>_pairs`.
pub fn pairs_dataset_name(judge: &Judge) -> String {
    format!("flywheel_{}_pairs", judge.slug())
}

fn config_head(opts: &ExportOptions<'_>, what: &str) -> String {
    let b = opts.format.image_bounds();
    let dir = std::fs::canonicalize(&opts.out).unwrap_or_else(|_| opts.out.clone());
    format!(
        "# precritic {} flywheel export: {what}\n# Launch: llamafactory-cli train <this file>. Fill in output_dir and the batch sizes for your GPUs.\n\
         model_name_or_path: {}\ntrust_remote_code: true\n# The agent's own image bounds ({} prompt), not LLaMA-Factory's defaults.\nimage_min_pixels: {}\nimage_max_pixels: {}\n\
         template: qwen2_vl\ndataset_dir: {}\n# Only the current step's answer is trained; earlier turns are context.\nmask_history: true\ncutoff_len: 32768\n\
         preprocessing_num_workers: 16\nbf16: true\nfreeze_vision_tower: true\nper_device_train_batch_size: 1\ngradient_accumulation_steps: 8\nlr_scheduler_type: cosine\nwarmup_ratio: 0.1\nlogging_steps: 10\nsave_strategy: epoch\n",
        env!("CARGO_PKG_VERSION"),
        opts.format.base_model(),
        opts.format.name(),
        b.min_pixels,
        b.max_pixels,
        dir.display(),
    )
}

fn sft_config(opts: &ExportOptions<'_>, dataset: &str, judge: &str, policy: &str) -> String {
    format!(
        "{}stage: sft\ndo_train: true\nfinetuning_type: full\ndataset: {dataset}\nlearning_rate: 1.0e-5\n# The paper trained the filtered set for 2 epochs (the full set 1); --repeat K repeats samples instead.\nnum_train_epochs: 2.0\noutput_dir: saves/flywheel-{}-{}\n",
        config_head(opts, &format!("SFT of the agent on steps judged by {judge}, policy {policy}")),
        harness::spec::slug(judge),
        harness::spec::slug(policy),
    )
}

fn dpo_config(opts: &ExportOptions<'_>, dataset: &str, judge: &str) -> String {
    format!(
        "{}stage: dpo\ndo_train: true\nfinetuning_type: full\ndataset: {dataset}\npref_beta: 0.1\npref_loss: sigmoid\nlearning_rate: 5.0e-7\nnum_train_epochs: 1.0\noutput_dir: saves/flywheel-dpo-{}\n",
        config_head(opts, &format!("DPO of the agent on (rejected, chosen) pairs judged by {judge}")),
        harness::spec::slug(judge),
    )
}

/// `dataset_info.json` entries for every judge × policy exported.
pub fn dataset_info(judges: &[Judge], policies: &[Policy]) -> Value {
    let mut info = serde_json::Map::new();
    for j in judges {
        for p in policies {
            let file = format!("{}/{}/llamafactory.jsonl", j.slug(), harness::spec::slug(&p.name()));
            info.insert(
                dataset_name(j, &p.name()),
                json!({"file_name": file, "formatting": "sharegpt", "columns": {"messages": "conversations", "system": "system", "images": "images"}}),
            );
        }
        info.insert(
            pairs_dataset_name(j),
            json!({
                "file_name": format!("{}/pairs_llamafactory.jsonl", j.slug()),
                "formatting": "sharegpt",
                "ranking": true,
                "columns": {"messages": "conversations", "chosen": "chosen", "rejected": "rejected", "system": "system", "images": "images"},
            }),
        );
    }
    Value::Object(info)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turns_of_one_role_are_joined_so_user_and_assistant_alternate() {
        let turns = vec![
            (Role::System, "sys".to_string()),
            (Role::User, "prompt".to_string()),
            (Role::Assistant, "old 1".to_string()),
            (Role::Assistant, "old 2".to_string()),
            (Role::User, "<image>".to_string()),
            (Role::Assistant, "recent".to_string()),
            (Role::User, "<image>".to_string()),
        ];
        let sample = ChatSample { turns, images: vec!["images/a.png".into(), "images/b.png".into()] };
        let (lf, swift) = sft_lines(&sample, "answer").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(lf["system"], "sys");
        let conv = lf["conversations"].as_array().cloned().unwrap_or_default();
        let roles: Vec<&str> = conv.iter().filter_map(|t| t["from"].as_str()).collect();
        assert_eq!(roles, vec!["human", "gpt", "human", "gpt", "human", "gpt"]);
        assert_eq!(conv[1]["value"], "old 1\nold 2");
        assert_eq!(conv[5]["value"], "answer");
        assert_eq!(swift["messages"][0]["role"], "system");
        assert_eq!(swift["messages"].as_array().map(Vec::len), Some(7));
        let pair = pair_line(&sample, "good", "bad");
        assert_eq!(pair["conversations"].as_array().map(Vec::len), Some(5), "the conversation ends with the user's turn");
        assert_eq!((pair["chosen"]["value"].as_str(), pair["rejected"]["value"].as_str()), (Some("good"), Some("bad")));
    }
}
