//! OSWorld task setup (`config` steps) and `evaluator.postconfig`: the step types that are plain
//! HTTP calls to the VM server run here, the rest go to the Python sidecar, one step at a time
//! and in order, with the same parameters `SetupController._<type>_setup` takes.

use std::path::{Path, PathBuf};
use std::time::Duration;

use harness::{ComponentError, Size};
use serde_json::Value;

use super::client::VmClient;
use crate::remote::{Body, RetryPolicy, ServerClient};

/// The step types run natively.
pub const NATIVE_TYPES: &[&str] = &["launch", "open", "execute", "command", "sleep", "activate_window", "close_window", "download", "upload_file"];

/// Whether `step` runs natively (else it needs the sidecar).
pub fn is_native(step: &Value) -> bool {
    let ty = step.get("type").and_then(Value::as_str).unwrap_or("");
    // `execute` with `until` polls the command's output in Python; leave it to upstream's code.
    NATIVE_TYPES.contains(&ty) && !(ty == "execute" && step.pointer("/parameters/until").is_some_and(|u| !u.is_null()))
}

/// What the placeholders of `execute` commands expand to.
#[derive(Debug, Clone)]
pub struct Placeholders {
    /// `{CLIENT_PASSWORD}`.
    pub client_password: String,
    /// `{SCREEN_WIDTH}` / `{SCREEN_HEIGHT}` (and `_HALF`).
    pub screen: Size,
}

impl Placeholders {
    fn expand(&self, s: &str) -> String {
        let (w, h) = (self.screen.width, self.screen.height);
        s.replace("{CLIENT_PASSWORD}", &self.client_password)
            .replace("{SCREEN_WIDTH_HALF}", &(w / 2).to_string())
            .replace("{SCREEN_HEIGHT_HALF}", &(h / 2).to_string())
            .replace("{SCREEN_WIDTH}", &w.to_string())
            .replace("{SCREEN_HEIGHT}", &h.to_string())
    }

    fn expand_value(&self, v: &Value) -> Value {
        match v {
            Value::String(s) => Value::String(self.expand(s)),
            Value::Array(xs) => Value::Array(xs.iter().map(|x| self.expand_value(x)).collect()),
            other => other.clone(),
        }
    }
}

fn param<'a>(step: &'a Value, name: &str) -> Result<&'a Value, ComponentError> {
    let ty = step.get("type").and_then(Value::as_str).unwrap_or("?");
    step.pointer(&format!("/parameters/{name}")).ok_or_else(|| ComponentError::fatal(format!("setup step `{ty}`: missing parameter `{name}`")))
}

fn param_str<'a>(step: &'a Value, name: &str) -> Result<&'a str, ComponentError> {
    let ty = step.get("type").and_then(Value::as_str).unwrap_or("?");
    param(step, name)?.as_str().ok_or_else(|| ComponentError::fatal(format!("setup step `{ty}`: parameter `{name}` is not a string")))
}

fn flag(step: &Value, name: &str) -> bool {
    step.pointer(&format!("/parameters/{name}")).and_then(Value::as_bool).unwrap_or(false)
}

/// Run one native step against `vm`. `cache` is the host-side download cache of the task.
pub async fn run_native(vm: &VmClient, step: &Value, placeholders: &Placeholders, cache: &Path) -> Result<(), ComponentError> {
    let ty = step.get("type").and_then(Value::as_str).unwrap_or("");
    match ty {
        "launch" => vm.launch(param(step, "command")?, flag(step, "shell")).await,
        "open" => vm.open_file(param_str(step, "path")?).await,
        "execute" | "command" => {
            let command = placeholders.expand_value(param(step, "command")?);
            let out = vm.setup_execute(&command, flag(step, "shell")).await?;
            tracing::debug!(returncode = out.returncode, "setup execute: {}", out.output.trim());
            Ok(())
        }
        "sleep" => {
            let secs = param(step, "seconds")?.as_f64().ok_or_else(|| ComponentError::fatal("setup step `sleep`: `seconds` is not a number"))?;
            tokio::time::sleep(Duration::from_secs_f64(secs.clamp(0.0, 3600.0))).await;
            Ok(())
        }
        "activate_window" | "close_window" => {
            let route = if ty == "activate_window" { "/setup/activate_window" } else { "/setup/close_window" };
            vm.window(route, param_str(step, "window_name")?, flag(step, "strict"), flag(step, "by_class")).await
        }
        "download" => {
            let files = param(step, "files")?.as_array().ok_or_else(|| ComponentError::fatal("setup step `download`: `files` is not a list"))?;
            for (i, f) in files.iter().enumerate() {
                let get = |k: &str| {
                    f.get(k).and_then(Value::as_str).ok_or_else(|| ComponentError::fatal(format!("setup step `download`: `files[{i}].{k}` is missing")))
                };
                let (url, path) = (get("url")?, get("path")?);
                let bytes = download(url, cache).await?;
                vm.upload(path, bytes).await?;
            }
            Ok(())
        }
        "upload_file" => {
            let files = param(step, "files")?.as_array().ok_or_else(|| ComponentError::fatal("setup step `upload_file`: `files` is not a list"))?;
            for (i, f) in files.iter().enumerate() {
                let get = |k: &str| {
                    f.get(k).and_then(Value::as_str).ok_or_else(|| ComponentError::fatal(format!("setup step `upload_file`: `files[{i}].{k}` is missing")))
                };
                let (local, path) = (get("local_path")?, get("path")?);
                let bytes = std::fs::read(local).map_err(|e| ComponentError::fatal(format!("setup step `upload_file`: {local}: {e}")))?;
                vm.upload(path, bytes).await?;
            }
            Ok(())
        }
        other => Err(ComponentError::fatal(format!("setup step `{other}` is not run natively"))),
    }
}

/// Fetch `url` on the host, through a cache keyed by the URL (OSWorld downloads on the host too).
async fn download(url: &str, cache: &Path) -> Result<Vec<u8>, ComponentError> {
    let name = url.rsplit('/').next().unwrap_or("file").split('?').next().unwrap_or("file");
    let cached: PathBuf = cache.join(format!("{}_{}", &harness::observation::hex_sha256(url.as_bytes())[..16], sanitize(name)));
    if let Ok(bytes) = std::fs::read(&cached) {
        return Ok(bytes);
    }
    let client = ServerClient::new(url, RetryPolicy::default())?;
    let a = client.ok(reqwest::Method::GET, "", &[], &Body::Empty, Duration::from_secs(600)).await?;
    if let Err(e) = std::fs::create_dir_all(cache).and_then(|_| std::fs::write(&cached, &a.body)) {
        tracing::warn!(path = %cached.display(), "cannot cache a download: {e}");
    }
    Ok(a.body)
}

fn sanitize(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') { c } else { '_' }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn placeholders_and_routing() {
        let p = Placeholders { client_password: "pw".into(), screen: Size { width: 1920, height: 1080 } };
        let v = p.expand_value(&json!(["echo", "{CLIENT_PASSWORD} {SCREEN_WIDTH}x{SCREEN_HEIGHT} {SCREEN_WIDTH_HALF}"]));
        assert_eq!(v, json!(["echo", "pw 1920x1080 960"]));
        assert!(is_native(&json!({"type": "execute", "parameters": {"command": "ls"}})));
        assert!(!is_native(&json!({"type": "execute", "parameters": {"command": "ls", "until": {"returncode": 0}}})));
        assert!(!is_native(&json!({"type": "chrome_open_tabs", "parameters": {"urls_to_open": []}})));
    }
}
