//! OSWorld tasks from a checkout's `evaluation_examples/`: a meta file (`test_all.json`, a map
//! domain → example ids) and one JSON file per task under `examples/<domain>/<id>.json`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use harness::{Platform, TaskInfo};
use serde_json::Value;

/// OSWorld's default step budget (`--max_steps 15` in its runners).
pub const DEFAULT_MAX_STEPS: usize = 15;

/// Why tasks could not be loaded; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file is not what OSWorld writes.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the field.
        message: String,
    },
}

/// One task config, as OSWorld's `DesktopEnv.reset(task_config=...)` takes it.
#[derive(Debug, Clone)]
pub struct OsWorldTask {
    /// `<domain>/<id>`.
    pub key: String,
    /// The domain (meta-file key).
    pub domain: String,
    /// The example id.
    pub id: String,
    /// The instruction.
    pub instruction: String,
    /// `config`: the setup steps.
    pub config: Vec<Value>,
    /// The whole file, for the sidecar's evaluation.
    pub raw: Value,
    /// `evaluator.func == "infeasible"`.
    pub infeasible: bool,
}

/// Where a missing meta file was looked for, and where it may be instead.
fn missing_meta_hint(examples_root: &Path, meta: &Path) -> String {
    let mut m = "no such file".to_string();
    if meta.is_relative() {
        let cwd = std::env::current_dir().map(|d| d.display().to_string()).unwrap_or_else(|_| "the working directory".into());
        m.push_str(&format!("; a relative --osworld-meta is read from the working directory ({cwd})"));
        let beside = examples_root.join(meta);
        if beside.exists() {
            m.push_str(&format!(", not from --osworld-examples: did you mean {}?", beside.display()));
        }
    }
    if !examples_root.is_dir() {
        m.push_str(&format!("; --osworld-examples {} is not a directory either (give your OSWorld checkout's evaluation_examples)", examples_root.display()));
    }
    m
}

fn format_err(path: &Path, message: impl Into<String>) -> TaskError {
    TaskError::Format { path: path.to_path_buf(), message: message.into() }
}

fn read_json(path: &Path) -> Result<Value, TaskError> {
    let text = std::fs::read_to_string(path).map_err(|source| TaskError::Io { path: path.to_path_buf(), source })?;
    serde_json::from_str(&text).map_err(|e| format_err(path, format!("line {}, column {}: {e}", e.line(), e.column())))
}

/// Load the tasks the meta file lists, restricted to `domains` (empty: all), in meta order.
pub fn load(examples_root: &Path, meta: &Path, domains: &[String]) -> Result<Vec<OsWorldTask>, TaskError> {
    if !meta.exists() {
        return Err(format_err(meta, missing_meta_hint(examples_root, meta)));
    }
    let meta_value = read_json(meta)?;
    let Value::Object(map) = &meta_value else {
        return Err(format_err(meta, "expected an object mapping each domain to a list of example ids"));
    };
    for d in domains {
        if !map.contains_key(d) {
            let known: Vec<&str> = map.keys().map(String::as_str).collect();
            return Err(format_err(meta, format!("no domain `{d}`; it has: {}", known.join(", "))));
        }
    }
    let mut out = Vec::new();
    for (domain, ids) in map {
        if !domains.is_empty() && !domains.contains(domain) {
            continue;
        }
        let Value::Array(ids) = ids else {
            return Err(format_err(meta, format!("field `{domain}`: expected a list of example ids")));
        };
        for (i, id) in ids.iter().enumerate() {
            let Some(id) = id.as_str() else {
                return Err(format_err(meta, format!("field `{domain}[{i}]`: expected a string id")));
            };
            let path = examples_root.join("examples").join(domain).join(format!("{id}.json"));
            out.push(parse_task(&path, domain, id, read_json(&path)?)?);
        }
    }
    Ok(out)
}

/// One task file's contents.
pub fn parse_task(path: &Path, domain: &str, id: &str, raw: Value) -> Result<OsWorldTask, TaskError> {
    let field = |name: &str| raw.get(name).ok_or_else(|| format_err(path, format!("missing field `{name}`")));
    let file_id = field("id")?.as_str().ok_or_else(|| format_err(path, "field `id`: expected a string"))?;
    if file_id != id {
        return Err(format_err(path, format!("field `id` is `{file_id}` but the meta file lists it as `{id}`")));
    }
    let instruction = field("instruction")?.as_str().ok_or_else(|| format_err(path, "field `instruction`: expected a string"))?.to_string();
    let config = match raw.get("config") {
        None | Some(Value::Null) => vec![],
        Some(Value::Array(steps)) => {
            for (i, s) in steps.iter().enumerate() {
                if s.get("type").and_then(Value::as_str).is_none() {
                    return Err(format_err(path, format!("field `config[{i}].type`: expected a string")));
                }
            }
            steps.clone()
        }
        Some(_) => return Err(format_err(path, "field `config`: expected a list of setup steps")),
    };
    let evaluator = field("evaluator")?;
    let func = evaluator.get("func").ok_or_else(|| format_err(path, "missing field `evaluator.func`"))?;
    let infeasible = func.as_str() == Some("infeasible");
    Ok(OsWorldTask { key: format!("{domain}/{id}"), domain: domain.to_string(), id: id.to_string(), instruction, config, raw: raw.clone(), infeasible })
}

/// The harness's view of a task.
pub fn task_info(t: &OsWorldTask) -> TaskInfo {
    let title: String = t.instruction.chars().take(120).collect();
    TaskInfo { id: t.key.clone(), platform: Platform::Desktop, app: t.domain.clone(), title, max_steps: Some(DEFAULT_MAX_STEPS), instruction: None }
}

/// Tasks by key.
pub fn index(tasks: Vec<OsWorldTask>) -> BTreeMap<String, OsWorldTask> {
    tasks.into_iter().map(|t| (t.key.clone(), t)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_meta_and_names_bad_fields() {
        let dir = tempfile::tempdir().unwrap();
        let ex = dir.path().join("examples/os");
        std::fs::create_dir_all(&ex).unwrap();
        std::fs::write(dir.path().join("test_all.json"), r#"{"os": ["a1", "b2"]}"#).unwrap();
        std::fs::write(
            ex.join("a1.json"),
            r#"{"id": "a1", "instruction": "Do it", "config": [{"type": "sleep", "parameters": {"seconds": 1}}], "evaluator": {"func": "infeasible"}}"#,
        )
        .unwrap();
        std::fs::write(ex.join("b2.json"), r#"{"id": "b2", "instruction": "Other", "evaluator": {"func": "exact_match"}}"#).unwrap();
        let tasks = load(dir.path(), &dir.path().join("test_all.json"), &[]).unwrap();
        assert_eq!(tasks.iter().map(|t| t.key.as_str()).collect::<Vec<_>>(), ["os/a1", "os/b2"]);
        assert!(tasks[0].infeasible && !tasks[1].infeasible);
        assert_eq!(task_info(&tasks[0]).max_steps, Some(15));
        let e = load(dir.path(), &dir.path().join("test_all.json"), &["chrome".into()]).unwrap_err().to_string();
        assert!(e.contains("no domain `chrome`") && e.contains("test_all.json"), "{e}");
        std::fs::write(ex.join("b2.json"), r#"{"id": "b2", "instruction": 3, "evaluator": {}}"#).unwrap();
        let e = load(dir.path(), &dir.path().join("test_all.json"), &[]).unwrap_err().to_string();
        assert!(e.contains("b2.json") && e.contains("field `instruction`"), "{e}");
        std::fs::write(ex.join("b2.json"), "{\"id\": \"b2\",\n \"instruction\": }").unwrap();
        let e = load(dir.path(), &dir.path().join("test_all.json"), &[]).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
    }
}
