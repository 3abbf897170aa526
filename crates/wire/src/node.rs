//! Node creation and the removal of what crashed processes left behind.
//!
//! A process killed with SIGKILL cannot remove its iceoryx2 node, ports
//! and shared memory. iceoryx2 detects such a node by its monitoring token
//! (a lock the kernel released when the process died); whoever starts next
//! removes its resources and its registrations in every service, so the
//! next daemon or subscriber opens the services as if nothing had
//! happened. Every HydraView node does this before creating ports, and
//! reports what it removed ([`CleanupReport`]; this crate logs nothing,
//! the caller decides what to say).
//!
//! Also here: the process's iceoryx2 configuration, chosen once for every
//! node of the process, publishers and subscribers alike.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use iceoryx2::node::{NodeBuilder, NodeCleanupFailure, NodeState};
use iceoryx2::prelude::{
    CallbackProgression, Config, FilePath, Node, NodeName, SemanticString, SignalHandlingMode,
};

use crate::{IpcService, TransportError};

/// Where this process's iceoryx2 configuration came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Iceoryx2ConfigSource {
    /// A file the application named (`transport.iceoryx2_config`).
    Named(PathBuf),
    /// The first file of iceoryx2's own search path that exists.
    Found(PathBuf),
    /// No file: iceoryx2's built-in defaults, what every process without
    /// a config file uses, so subscribers in any language agree.
    Defaults,
}

impl std::fmt::Display for Iceoryx2ConfigSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Iceoryx2ConfigSource::Named(p) => write!(f, "{} (named)", p.display()),
            Iceoryx2ConfigSource::Found(p) => write!(f, "{}", p.display()),
            Iceoryx2ConfigSource::Defaults => write!(f, "built-in defaults"),
        }
    }
}

/// The process's iceoryx2 configuration, chosen once. Every HydraView node
/// is created with it explicitly: left to itself, iceoryx2 looks for a
/// file on the first node and, finding none, prints "No config file was
/// loaded" at warning level on every start, which reads like a fault.
static ICEORYX2_CONFIG: OnceLock<(Config, Iceoryx2ConfigSource)> = OnceLock::new();

/// Serializes the first choice so that two threads cannot load two files.
static CHOOSING: Mutex<()> = Mutex::new(());

/// iceoryx2 0.10's search path, in its order: `config/iceoryx2.toml` under
/// the working directory, `~/.config/iceoryx2/iceoryx2.toml`, then
/// `/etc/iceoryx2/iceoryx2.toml`. The names come from iceoryx2's own
/// constants so that a process of ours and, say, a Python subscriber pick
/// the same file. The home directory is `$HOME` (iceoryx2 reads the
/// password database; they differ only for a process that changed it).
pub fn iceoryx2_search_path() -> Vec<PathBuf> {
    let name = Config::default_config_file_name().to_string();
    let dir = Config::relative_config_path().to_string();
    let mut paths = vec![PathBuf::from(
        Config::default_config_file_path().to_string(),
    )];
    if let Some(home) = std::env::var_os("HOME").filter(|h| !h.is_empty()) {
        paths.push(PathBuf::from(home).join(".config").join(&dir).join(&name));
    }
    paths.push(Path::new("/etc").join(&dir).join(&name));
    paths
}

/// How a config file becomes a [`Config`]: [`read_iceoryx2_config`] here,
/// or a reader that explains TOML errors in more detail (the daemon's,
/// which has a TOML parser at hand).
pub type ConfigReader = fn(&Path) -> Result<Config, TransportError>;

/// Reads an iceoryx2 config file with iceoryx2's own `Config::from_file`
/// (keys left out keep iceoryx2's defaults). The OS's reason is in the
/// error when the file cannot be opened; for a file that is not an
/// iceoryx2 config, iceoryx2's error kind (its log has the TOML detail).
pub fn read_iceoryx2_config(path: &Path) -> Result<Config, TransportError> {
    let err = |reason: String| TransportError::Iceoryx2Config {
        path: path.to_path_buf(),
        reason,
    };
    std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let file = FilePath::new(path.as_os_str().as_encoded_bytes())
        .map_err(|e| err(format!("not a path iceoryx2 accepts: {e:?}")))?;
    Config::from_file(&file).map_err(|e| err(format!("not an iceoryx2 config: {e:?}")))
}

/// Decides the config: `named` if given, else the first existing file of
/// `search`, else the defaults, reading files with `read`. A file that
/// exists but cannot be read is an error, not a reason to try the next
/// one: running on another config than the subscribers means not seeing
/// each other's services.
fn resolve_iceoryx2_config(
    named: Option<&Path>,
    search: &[PathBuf],
    read: ConfigReader,
) -> Result<(Config, Iceoryx2ConfigSource), TransportError> {
    if let Some(path) = named {
        return Ok((read(path)?, Iceoryx2ConfigSource::Named(path.to_path_buf())));
    }
    for path in search {
        if path.exists() {
            return Ok((read(path)?, Iceoryx2ConfigSource::Found(path.clone())));
        }
    }
    Ok((Config::default(), Iceoryx2ConfigSource::Defaults))
}

/// Chooses this process's iceoryx2 config: the file `named` (the daemon's
/// `transport.iceoryx2_config`), or when None what iceoryx2 itself would
/// find, or its defaults. Call it before the first publisher or
/// subscriber; without a call the first node does it with None. Asking
/// again for the same choice is fine, naming another file once one is in
/// use is an error (nodes of one process must share a config).
pub fn use_iceoryx2_config(named: Option<&Path>) -> Result<Iceoryx2ConfigSource, TransportError> {
    use_iceoryx2_config_with(named, read_iceoryx2_config)
}

/// [`use_iceoryx2_config`] reading the file with `read` (used only if this
/// call is the one that makes the choice).
pub fn use_iceoryx2_config_with(
    named: Option<&Path>,
    read: ConfigReader,
) -> Result<Iceoryx2ConfigSource, TransportError> {
    let (_, source) = chosen(named, read)?;
    match (named, source) {
        (Some(path), Iceoryx2ConfigSource::Named(used)) if used != path => {
            Err(TransportError::Iceoryx2Config {
                path: path.to_path_buf(),
                reason: format!("this process already uses {}", used.display()),
            })
        }
        (Some(path), Iceoryx2ConfigSource::Found(_) | Iceoryx2ConfigSource::Defaults) => {
            Err(TransportError::Iceoryx2Config {
                path: path.to_path_buf(),
                reason: format!("this process already uses {source}"),
            })
        }
        _ => Ok(source.clone()),
    }
}

/// The process's config, chosen on first use.
fn chosen(
    named: Option<&Path>,
    read: ConfigReader,
) -> Result<&'static (Config, Iceoryx2ConfigSource), TransportError> {
    if let Some(c) = ICEORYX2_CONFIG.get() {
        return Ok(c);
    }
    // A poisoned lock only means another thread panicked while choosing;
    // the OnceLock tells whether it got as far as setting.
    let _guard = CHOOSING.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(c) = ICEORYX2_CONFIG.get() {
        return Ok(c);
    }
    let (config, source) = resolve_iceoryx2_config(named, &iceoryx2_search_path(), read)?;
    if let Iceoryx2ConfigSource::Named(path) | Iceoryx2ConfigSource::Found(path) = &source {
        // Also make it iceoryx2's global config, which it falls back to
        // where no node is at hand (removing a dead node whose details are
        // gone); it was read fine just above.
        if let Ok(file) = FilePath::new(path.as_os_str().as_encoded_bytes()) {
            let _ = Config::setup_global_config_from_file(&file);
        }
    }
    Ok(ICEORYX2_CONFIG.get_or_init(|| (config, source)))
}

/// The config every HydraView node and node listing uses.
pub(crate) fn iceoryx2_config() -> Result<&'static Config, TransportError> {
    chosen(None, read_iceoryx2_config).map(|(config, _)| config)
}

/// What a cleanup pass found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub removed: u64,
    /// Dead nodes another process (a subscriber starting at the same time)
    /// was removing or had just removed: the outcome wanted. Also counts
    /// the nodes iceoryx2's own pass after node creation could not remove,
    /// since it does not say why (a real failure is in `failed` already).
    pub raced: u64,
    /// Dead nodes that could not be removed (another user's, or an error
    /// iceoryx2 did not explain); their resources stay until someone with
    /// the rights removes them.
    pub failed: u64,
}

impl CleanupReport {
    /// Adds another pass's counts.
    pub fn add(&mut self, other: CleanupReport) {
        self.removed += other.removed;
        self.raced += other.raced;
        self.failed += other.failed;
    }
}

/// Options of the node a publisher or subscriber creates.
#[derive(Clone, Debug)]
pub struct NodeOptions {
    /// Node name, shown by `iox2 node list`.
    pub name: String,
    /// Whether iceoryx2 installs SIGINT/SIGTERM handlers. The daemon turns
    /// this off: its pipeline owns the signals (graceful stop, sd_notify).
    pub handle_signals: bool,
}

impl NodeOptions {
    /// A node named `name` that leaves signals alone.
    pub fn named(name: &str) -> NodeOptions {
        NodeOptions {
            name: name.to_owned(),
            handle_signals: false,
        }
    }
}

/// Removes the resources of every dead iceoryx2 node this process may
/// access (all services, not only HydraView's).
pub fn cleanup_stale_resources() -> Result<CleanupReport, TransportError> {
    let mut report = CleanupReport::default();
    let mut dead = Vec::new();
    Node::<IpcService>::list(iceoryx2_config()?, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::Node {
        node: "(listing nodes)".to_owned(),
        source: Box::new(e),
    })?;
    for view in dead {
        match view.try_remove_stale_resources() {
            Ok(()) => report.removed += 1,
            // Another process (a subscriber starting at the same time) is
            // removing or has removed it: the outcome wanted, nothing for
            // an operator to act on.
            Err(
                NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode
                | NodeCleanupFailure::ResourcesAlreadyCleanedUp,
            ) => report.raced += 1,
            Err(_) => report.failed += 1,
        }
    }
    Ok(report)
}

/// Cleans up dead nodes, then creates a node of this process with the
/// process's iceoryx2 config; what every publisher and subscriber does
/// first. Returns the node and what the cleanup removed.
pub fn open_node(opts: &NodeOptions) -> Result<(Node<IpcService>, CleanupReport), TransportError> {
    let node_err = |source: Box<dyn std::error::Error + Send + Sync>| TransportError::Node {
        node: opts.name.clone(),
        source,
    };
    let mut report = cleanup_stale_resources()?;
    let name = NodeName::new(&opts.name).map_err(|e| node_err(Box::new(e)))?;
    let mode = if opts.handle_signals {
        SignalHandlingMode::HandleTerminationRequests
    } else {
        SignalHandlingMode::Disabled
    };
    let node = NodeBuilder::new()
        .config(iceoryx2_config()?)
        .name(&name)
        .signal_handling_mode(mode)
        .create::<IpcService>()
        .map_err(|e| node_err(Box::new(e)))?;
    // A node may have died between the list above and our creation.
    let late = node.try_cleanup_dead_nodes();
    // iceoryx2's pass does not say why a node failed: after the pass above
    // (which counted each real failure), that is another process racing
    // us to it, or one of those failures again.
    report.add(CleanupReport {
        removed: late.cleanups,
        raced: late.failed_cleanups,
        failed: 0,
    });
    Ok((node, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch directory of this test process.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hv-iox2cfg-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("scratch dir");
        dir
    }

    #[test]
    fn no_file_means_iceoryx2s_defaults() {
        let dir = scratch("none");
        let search = [dir.join("a/iceoryx2.toml"), dir.join("b/iceoryx2.toml")];
        let (config, source) =
            resolve_iceoryx2_config(None, &search, read_iceoryx2_config).expect("defaults");
        assert_eq!(source, Iceoryx2ConfigSource::Defaults);
        assert_eq!(config, Config::default());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn first_existing_file_of_the_search_path_wins() {
        let dir = scratch("found");
        let (first, second) = (dir.join("first.toml"), dir.join("second.toml"));
        std::fs::write(&second, "[global]\nprefix = \"hvsecond_\"\n").expect("write");
        let search = [first.clone(), second.clone()];
        let (config, source) =
            resolve_iceoryx2_config(None, &search, read_iceoryx2_config).expect("second");
        assert_eq!(source, Iceoryx2ConfigSource::Found(second.clone()));
        assert_eq!(config.global.prefix.to_string(), "hvsecond_");
        // Keys left out keep their defaults.
        assert_eq!(config.defaults, Config::default().defaults);

        std::fs::write(&first, "[global]\nprefix = \"hvfirst_\"\n").expect("write");
        let (config, source) =
            resolve_iceoryx2_config(None, &search, read_iceoryx2_config).expect("first");
        assert_eq!(source, Iceoryx2ConfigSource::Found(first.clone()));
        assert_eq!(config.global.prefix.to_string(), "hvfirst_");

        // A named file beats the search path.
        let named = dir.join("named.toml");
        std::fs::write(&named, "[global]\nprefix = \"hvnamed_\"\n").expect("write");
        let (config, source) =
            resolve_iceoryx2_config(Some(&named), &search, read_iceoryx2_config).expect("named");
        assert_eq!(source, Iceoryx2ConfigSource::Named(named.clone()));
        assert_eq!(config.global.prefix.to_string(), "hvnamed_");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_broken_file_is_an_error_not_a_fallback() {
        let dir = scratch("broken");
        let (broken, good) = (dir.join("broken.toml"), dir.join("good.toml"));
        std::fs::write(&broken, "[global]\nprefix = 7\n").expect("write");
        std::fs::write(&good, "").expect("write");
        let e = resolve_iceoryx2_config(None, &[broken.clone(), good], read_iceoryx2_config)
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("broken.toml") && msg.contains("not an iceoryx2 config"),
            "{msg}"
        );
        let e = resolve_iceoryx2_config(Some(&dir.join("missing.toml")), &[], read_iceoryx2_config)
            .unwrap_err();
        assert!(e.to_string().contains("missing.toml"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn search_path_is_iceoryx2s() {
        let paths = iceoryx2_search_path();
        assert_eq!(paths.first(), Some(&PathBuf::from("config/iceoryx2.toml")));
        assert_eq!(
            paths.last(),
            Some(&PathBuf::from("/etc/iceoryx2/iceoryx2.toml"))
        );
    }

    /// The process-wide choice: made once, the same choice again is fine,
    /// another one is refused. (The only test here that makes it.)
    #[test]
    fn the_process_keeps_its_first_choice() {
        let first = use_iceoryx2_config(None).expect("first choice");
        assert_eq!(use_iceoryx2_config(None).expect("same again"), first);
        let other = scratch("other").join("other.toml");
        std::fs::write(&other, "").expect("write");
        let e = use_iceoryx2_config(Some(&other)).unwrap_err();
        assert!(e.to_string().contains("already uses"), "{e}");
        assert!(std::ptr::eq(
            iceoryx2_config().expect("config"),
            &ICEORYX2_CONFIG.get().expect("chosen").0
        ));
        let _ = std::fs::remove_file(&other);
    }
}
