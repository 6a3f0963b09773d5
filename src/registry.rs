//! Specs to components: the one place that knows every crate's constructors.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{anyhow, bail, Context, Result};
use harness::model::{Backends, ClientOptions, ModelClient, ModelConfig, PriceTable, ResponseCache};
use harness::{Agent, Critic, EnvironmentProvider, Spec};

use crate::cli::RealEnvArgs;

/// Environments precritic can build.
pub(crate) const ENVIRONMENTS: &[(&str, &str)] = &[
    ("sim", "the embedded GUI simulator (default; no VM, no key, no GPU)"),
    ("osworld", "OSWorld VM servers (--osworld-url, --osworld-examples; sidecar: --osworld-python)"),
    ("androidworld", "AndroidWorld servers (--androidworld-url)"),
];

fn did_you_mean(name: &str, known: &[String]) -> String {
    let best = known.iter().map(|k| (edit_distance(name, k), k)).min();
    match best {
        Some((d, k)) if d <= 2 + name.len() / 4 => format!(" (did you mean `{k}`?)"),
        _ => String::new(),
    }
}

fn edit_distance(a: &str, b: &str) -> usize {
    let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.iter().enumerate() {
        let mut cur = vec![i + 1];
        for (j, cb) in b.iter().enumerate() {
            cur.push((prev[j] + usize::from(ca != cb)).min(prev[j + 1] + 1).min(cur[j] + 1));
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The bare names of a component table (`random:P` is listed as `random`).
fn names(list: &[(&str, &str)]) -> Vec<String> {
    list.iter().map(|(n, _)| n.split(':').next().unwrap_or(n).to_string()).collect()
}

/// An environment provider and how many episodes it can run at once (`None`: no limit of its own).
pub(crate) struct BuiltEnvironment {
    pub spec: Spec,
    pub provider: Arc<dyn EnvironmentProvider>,
    pub servers: Option<usize>,
}

/// Where `precritic env setup osworld` puts its virtual environment.
pub(crate) fn default_osworld_venv() -> PathBuf {
    ResponseCache::default_dir().parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from(".precritic-cache")).join("osworld-venv")
}

fn venv_python(venv: &Path) -> PathBuf {
    venv.join("bin").join("python")
}

fn read_url_file(path: &Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut urls = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        if !(line.starts_with("http://") || line.starts_with("https://")) {
            bail!("{}: line {}: `{line}` is not an http:// URL", path.display(), i + 1);
        }
        urls.push(line.to_string());
    }
    Ok(urls)
}

pub(crate) fn osworld_config(real: &RealEnvArgs, extra_urls: &[String]) -> Result<envs::osworld::OsWorldConfig> {
    let mut urls: Vec<String> = real.osworld_urls.iter().chain(extra_urls).cloned().collect();
    if let Some(f) = &real.osworld_urls_file {
        urls.extend(read_url_file(f)?);
    }
    let domains: Vec<String> = if real.osworld_domain.trim() == "all" {
        vec![]
    } else {
        real.osworld_domain.split(',').map(|d| d.trim().to_string()).filter(|d| !d.is_empty()).collect()
    };
    if !(0.0..=3600.0).contains(&real.osworld_settle) {
        bail!("--osworld-settle must be between 0 and 3600 seconds");
    }
    let python = match &real.osworld_python {
        Some(p) => Some(p.clone()),
        None => Some(venv_python(&default_osworld_venv())).filter(|p| p.exists()),
    };
    let cache_dir = default_osworld_venv().with_file_name("osworld-cache");
    let sidecar = python.map(|python| envs::osworld::sidecar::SidecarConfig {
        python,
        pythonpath: None,
        work_dir: cache_dir.clone(),
        timeout: std::time::Duration::from_secs(900),
    });
    Ok(envs::osworld::OsWorldConfig {
        urls,
        meta: real.osworld_meta.clone().unwrap_or_else(|| real.osworld_examples.join("test_all.json")),
        examples: real.osworld_examples.clone(),
        domains,
        settle: std::time::Duration::from_secs_f64(real.osworld_settle),
        accessibility: !real.osworld_no_a11y,
        sidecar,
        // Read from the environment so that it never lands in a manifest's command line.
        client_password: std::env::var("OSWORLD_CLIENT_PASSWORD").unwrap_or_else(|_| "password".into()),
        wait_seconds: real.osworld_wait.clamp(0.0, 600.0),
        retry: envs::remote::RetryPolicy::default(),
        cache_dir,
    })
}

pub(crate) fn androidworld_config(real: &RealEnvArgs, extra_urls: &[String]) -> envs::androidworld::AndroidWorldConfig {
    envs::androidworld::AndroidWorldConfig {
        urls: real.androidworld_urls.iter().chain(extra_urls).cloned().collect(),
        family: real.androidworld_family.clone(),
        combinations: real.androidworld_combinations.max(1),
        seed: real.androidworld_seed,
        metadata: real.androidworld_metadata.clone(),
        retry: envs::remote::RetryPolicy::default(),
    }
}

/// Run `fut` to completion on a short-lived runtime (for providers that ask their servers for
/// the task list before the run's runtime exists).
fn block_on<F: std::future::Future>(fut: F) -> Result<F::Output> {
    let rt = crate::runtime::get()?;
    Ok(rt.block_on(fut))
}

pub(crate) fn environment(spec: &str, real: &RealEnvArgs) -> Result<BuiltEnvironment> {
    let spec = Spec::parse(spec)?;
    match spec.name.as_str() {
        "sim" => {
            spec.expect_params(&[])?;
            Ok(BuiltEnvironment { spec, provider: Arc::new(envs::sim::SimProvider), servers: None })
        }
        "osworld" => {
            spec.expect_params(&[])?;
            let config = osworld_config(real, &[])?;
            let servers = config.urls.len();
            let provider = envs::osworld::OsWorldProvider::new(config)?;
            Ok(BuiltEnvironment { spec, provider: Arc::new(provider), servers: Some(servers) })
        }
        "androidworld" => {
            spec.expect_params(&[])?;
            let config = androidworld_config(real, &[]);
            let servers = config.urls.len();
            let provider = block_on(envs::androidworld::AndroidWorldProvider::connect(config))??;
            Ok(BuiltEnvironment { spec, provider: Arc::new(provider), servers: Some(servers) })
        }
        other => {
            let known = names(ENVIRONMENTS);
            bail!("unknown environment `{other}`{}; known: {} (see `precritic components`)", did_you_mean(other, &known), known.join(", "))
        }
    }
}

pub(crate) fn agent(spec: &Spec, backends: &Backends) -> Result<Arc<dyn Agent>> {
    match agents::build(spec, backends) {
        Some(r) => Ok(Arc::from(r?)),
        None => {
            let known = names(agents::NAMES);
            Err(anyhow!("unknown agent `{}`{}; known: {} (see `precritic components`)", spec.name, did_you_mean(&spec.name, &known), known.join(", ")))
        }
    }
}

pub(crate) fn critic(spec: &Spec, backends: &Backends) -> Result<Arc<dyn Critic>> {
    match critics::build(spec, backends) {
        Some(r) => Ok(Arc::from(r?)),
        None => {
            let known = names(critics::NAMES);
            Err(anyhow!("unknown critic `{}`{}; known: {} (see `precritic components`)", spec.name, did_you_mean(&spec.name, &known), known.join(", ")))
        }
    }
}

pub(crate) fn outcome_critic(spec: &Spec, backends: &Backends) -> Result<Arc<dyn harness::OutcomeCritic>> {
    match critics::outcome::build(spec, backends) {
        Some(r) => Ok(Arc::from(r?)),
        None => {
            let known =
                ["self-report".to_string(), "local".to_string()].into_iter().chain(critics::api::KINDS.iter().map(|k| k.0.to_string())).collect::<Vec<_>>();
            Err(anyhow!("unknown outcome critic `{}`{}; known: {}", spec.name, did_you_mean(&spec.name, &known), known.join(", ")))
        }
    }
}

pub(crate) fn outcome_critics(list: &str, backends: &Backends) -> Result<Vec<Arc<dyn harness::OutcomeCritic>>> {
    Spec::parse_list(list)?.iter().map(|s| outcome_critic(s, backends)).collect()
}

pub(crate) fn agents(list: &str, backends: &Backends) -> Result<Vec<Arc<dyn Agent>>> {
    Spec::parse_list(list)?.iter().map(|s| agent(s, backends)).collect()
}

pub(crate) fn critics(list: &str, backends: &Backends) -> Result<Vec<Arc<dyn Critic>>> {
    Spec::parse_list(list)?.iter().map(|s| critic(s, backends)).collect()
}

/// The shared model client and configuration: `--config FILE`, else `./precritic.toml` when it
/// exists; the response cache unless `no_cache`.
pub(crate) fn backends(config: Option<&Path>, no_cache: bool) -> Result<Backends> {
    let path = match config {
        Some(p) => Some(p.to_path_buf()),
        None => Some(PathBuf::from("precritic.toml")).filter(|p| p.exists()),
    };
    let config = match &path {
        Some(p) => ModelConfig::load(p)?,
        None => ModelConfig::default(),
    };
    let mut prices = PriceTable::default();
    prices.extend(config.prices.clone());
    let cache = (!no_cache).then(|| ResponseCache::new(ResponseCache::default_dir()));
    let client = ModelClient::new(config.retry.apply(ClientOptions { cache, prices, ..ClientOptions::default() }))?;
    Ok(Backends { client, config })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_get_suggestions() {
        let b = backends(None, true).unwrap();
        let e = critics("none,rulez", &b).err().unwrap().to_string();
        assert!(e.contains("unknown critic `rulez`") && e.contains("did you mean `rules`"), "{e}");
        let e = agents("scriptd", &b).err().unwrap().to_string();
        assert!(e.contains("did you mean `scripted`"), "{e}");
        let e = environment("osworl", &RealEnvArgs::default()).err().unwrap().to_string();
        assert!(e.contains("unknown environment") && e.contains("did you mean `osworld`"), "{e}");
    }
}
