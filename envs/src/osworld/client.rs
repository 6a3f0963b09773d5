//! The routes of OSWorld's in-VM server (`desktop_env/server/main.py`, Flask, port 5000) that
//! precritic calls, with the request forms OSWorld's `PythonController` and `SetupController` send.

use std::time::Duration;

use harness::{ComponentError, Size};
use reqwest::Method;
use serde_json::{json, Value};

use crate::remote::{field, png_size, Body, RetryPolicy, ServerClient};

/// A client for one VM's server.
#[derive(Debug, Clone)]
pub struct VmClient {
    server: ServerClient,
}

/// What `/execute` answered.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecOutput {
    /// Exit status of the command.
    pub returncode: i64,
    /// Its standard output.
    pub output: String,
    /// Its standard error.
    pub error: String,
}

const SCREENSHOT_TIMEOUT: Duration = Duration::from_secs(10);
const EXECUTE_TIMEOUT: Duration = Duration::from_secs(90);
const SETUP_TIMEOUT: Duration = Duration::from_secs(300);

impl VmClient {
    /// A client for the server at `url` (`http://host:5000`).
    pub fn new(url: &str, retry: RetryPolicy) -> Result<Self, ComponentError> {
        Ok(VmClient { server: ServerClient::new(url, retry)? })
    }

    /// The server's base URL.
    pub fn url(&self) -> &str {
        self.server.base()
    }

    /// `GET /screenshot`: PNG bytes and their size.
    pub async fn screenshot(&self) -> Result<(Vec<u8>, Size), ComponentError> {
        let a = self.server.ok(Method::GET, "/screenshot", &[], &Body::Empty, SCREENSHOT_TIMEOUT).await?;
        let size = png_size(&a.body).ok_or_else(|| {
            ComponentError::transient(format!("GET {}/screenshot: the answer is not a PNG ({} bytes, {})", self.url(), a.body.len(), a.content_type))
        })?;
        Ok((a.body, size))
    }

    /// `POST /execute` with a pyautogui command, as `execute_python_command` sends it.
    pub async fn execute_python(&self, code: &str) -> Result<ExecOutput, ComponentError> {
        self.execute_route("/execute", super::pyautogui::execute_body(code), EXECUTE_TIMEOUT).await
    }

    /// `POST /setup/execute` with a command (list or string) and `shell`.
    pub async fn setup_execute(&self, command: &Value, shell: bool) -> Result<ExecOutput, ComponentError> {
        self.execute_route("/setup/execute", json!({"command": command, "shell": shell}), SETUP_TIMEOUT).await
    }

    async fn execute_route(&self, route: &str, body: Value, timeout: Duration) -> Result<ExecOutput, ComponentError> {
        let v = self.server.post_json(route, &[], &Body::Json(body), timeout).await?;
        let text = |k: &str| v.get(k).and_then(Value::as_str).unwrap_or("").to_string();
        if v.get("status").and_then(Value::as_str) == Some("error") {
            return Err(ComponentError::fatal(format!("POST {}{route}: {}", self.url(), text("message"))));
        }
        Ok(ExecOutput { returncode: v.get("returncode").and_then(Value::as_i64).unwrap_or(0), output: text("output"), error: text("error") })
    }

    /// `GET /accessibility`: the `AT` XML string.
    pub async fn accessibility(&self) -> Result<String, ComponentError> {
        let v = self.server.get_json("/accessibility", &[], Duration::from_secs(30)).await?;
        field(&v, "/accessibility", "AT")?.as_str().map(str::to_string).ok_or_else(|| ComponentError::fatal("/accessibility: `AT` is not a string"))
    }

    /// `POST /screen_size`.
    pub async fn screen_size(&self) -> Result<Size, ComponentError> {
        let v = self.server.post_json("/screen_size", &[], &Body::Empty, Duration::from_secs(10)).await?;
        let dim = |k: &str| {
            field(&v, "/screen_size", k).and_then(|x| x.as_u64().ok_or_else(|| ComponentError::fatal(format!("/screen_size: `{k}` is not a number"))))
        };
        Ok(Size { width: dim("width")? as u32, height: dim("height")? as u32 })
    }

    /// `GET /terminal`, the liveness probe: any HTTP answer means the server is up.
    pub async fn alive(&self) -> Result<(), ComponentError> {
        self.server.request(Method::GET, "/terminal", &[], &Body::Empty, Duration::from_secs(10)).await.map(|_| ())
    }

    /// `POST /file` (form field `file_path`): the file's bytes, or `None` when the VM has none.
    pub async fn file(&self, path: &str) -> Result<Option<Vec<u8>>, ComponentError> {
        let a = self.server.request(Method::POST, "/file", &[], &Body::Form(vec![("file_path".into(), path.into())]), Duration::from_secs(60)).await?;
        match a.status {
            200..=299 => Ok(Some(a.body)),
            404 => Ok(None),
            s => Err(ComponentError::fatal(format!("POST {}/file: HTTP {s}: {}", self.url(), a.text().trim()))),
        }
    }

    /// `POST /setup/upload` (multipart `file_path` + `file_data`).
    pub async fn upload(&self, path: &str, bytes: Vec<u8>) -> Result<(), ComponentError> {
        let name = path.rsplit('/').next().unwrap_or("file").to_string();
        let body = Body::Multipart { fields: vec![("file_path".into(), path.into())], file: ("file_data".into(), name, bytes) };
        self.server.ok(Method::POST, "/setup/upload", &[], &body, SETUP_TIMEOUT).await.map(|_| ())
    }

    /// `POST /setup/launch`.
    pub async fn launch(&self, command: &Value, shell: bool) -> Result<(), ComponentError> {
        self.server.ok(Method::POST, "/setup/launch", &[], &Body::Json(json!({"command": command, "shell": shell})), SETUP_TIMEOUT).await.map(|_| ())
    }

    /// `POST /setup/open_file`.
    pub async fn open_file(&self, path: &str) -> Result<(), ComponentError> {
        // The server polls for the window for up to 30 minutes.
        self.server.ok(Method::POST, "/setup/open_file", &[], &Body::Json(json!({"path": path})), Duration::from_secs(1800)).await.map(|_| ())
    }

    /// `POST /setup/activate_window` or `/setup/close_window`.
    pub async fn window(&self, route: &str, window_name: &str, strict: bool, by_class: bool) -> Result<(), ComponentError> {
        let body = json!({"window_name": window_name, "strict": strict, "by_class": by_class});
        self.server.ok(Method::POST, route, &[], &Body::Json(body), SETUP_TIMEOUT).await.map(|_| ())
    }
}
