//! The services of one run, their names, QoS and attributes.

use crate::TransportError;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::port_factory::{event as ev, publish_subscribe as ps};
use schemas::solver::Role;
use schemas::wire::{Control, FieldHeader, Status};

/// The iceoryx2 service flavour used by every process.
pub type Svc = ipc::Service;
pub type FieldService = ps::PortFactory<Svc, [f64], FieldHeader>;
pub type ControlService = ps::PortFactory<Svc, Control, ()>;
pub type StatusService = ps::PortFactory<Svc, Status, ()>;
pub type EventService = ev::PortFactory<Svc>;

/// Where the platform keeps POSIX shared memory (`shm_open`), iceoryx2's data segments, as
/// iceoryx2 itself defines it; its other files are under the root path of its configuration
/// (`Config::global`).
fn shm_dir() -> String {
    String::from_utf8_lossy(iceoryx2_pal_configuration::SHARED_MEMORY_DIRECTORY).into_owned()
}

/// A per-run prefix for iceoryx2's files (shared memory and its root directory): two runs never meet
/// (NOTES trap 10).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunPrefix(String);

impl RunPrefix {
    /// A fresh prefix from the process id and the clock.
    pub fn unique() -> Self {
        let nanos =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        RunPrefix(format!("bl{}x{:x}_", std::process::id(), nanos & 0xffff_ffff_ffff))
    }

    /// Accepts a prefix given on a command line: ASCII letters, digits and `_` only.
    pub fn parse(s: &str) -> Result<Self, TransportError> {
        if s.is_empty() || s.len() > 64 || !s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
            return Err(TransportError::protocol(format!("run prefix `{s}`: allowed 1–64 of [A-Za-z0-9_]")));
        }
        Ok(RunPrefix(s.to_string()))
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Removes what a finished run leaves behind in shared memory and iceoryx2's root: the
    /// resources of dead nodes (a solver killed by a signal, NOTES trap 7) and the prefix's
    /// node-management segment. Call only once no process of the run is alive.
    pub fn clean_up(&self) -> Result<(), TransportError> {
        let config = self.config()?;
        {
            // Creating a node cleans dead nodes of the prefix; then ask once more explicitly.
            let node = NodeBuilder::new()
                .config(&config)
                .create::<Svc>()
                .map_err(|e| TransportError::ipc("cleanup node", e))?;
            node.try_cleanup_dead_nodes();
        }
        // SAFETY: every process of this run has ended (the caller's contract), so nothing maps
        // the segment any more.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Svc>(&config) }
            .map(|_| ())
            .map_err(|e| TransportError::ipc("remove the node-management segment", e))
    }

    /// Removes what runs killed before they could clean up (a SIGKILL of the coupler) left in
    /// [`shm_dir`] and iceoryx2's root, node and service directories: the files of every prefix of [`Self::unique`]'s form
    /// whose coupler (the pid in the prefix) is gone and that has no live node left (an
    /// orphaned solver still running keeps its run's files). Returns the prefixes removed.
    pub fn clean_stale() -> Vec<String> {
        let global = Config::default().global;
        let dirs = [
            shm_dir(),
            global.root_path().to_string(),
            global.node_dir().to_string(),
            global.service_dir().to_string(),
        ];
        let mut prefixes = std::collections::BTreeSet::new();
        for dir in dirs {
            let Ok(entries) = std::fs::read_dir(dir) else { continue };
            prefixes.extend(entries.filter_map(|e| Self::of_dead_coupler(&e.ok()?.file_name().to_string_lossy())));
        }
        prefixes
            .into_iter()
            .filter(|p| {
                let prefix = RunPrefix(p.clone());
                let Ok(config) = prefix.config() else { return false };
                // dead nodes (and their resources) go first; a live one keeps the run
                let Ok(node) = NodeBuilder::new().config(&config).create::<Svc>() else { return false };
                node.try_cleanup_dead_nodes();
                let live = node_count(&config).is_none_or(|n| n > 1);
                drop(node);
                !live && prefix.clean_up().is_ok()
            })
            .collect()
    }

    /// The prefix of a file name of [`Self::unique`]'s form whose process no longer exists.
    fn of_dead_coupler(name: &str) -> Option<String> {
        let rest = name.strip_prefix("bl")?;
        let x = rest.find('x')?;
        let pid: u32 = rest[..x].parse().ok()?;
        let end = x + 1 + rest[x + 1..].find('_')?;
        if !rest[x + 1..end].bytes().all(|b| b.is_ascii_hexdigit()) || pid == std::process::id() {
            return None;
        }
        (!std::path::Path::new(&format!("/proc/{pid}")).exists()).then(|| format!("bl{}", &rest[..=end]))
    }

    fn config(&self) -> Result<Config, TransportError> {
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(self.0.as_bytes()).map_err(|e| TransportError::ipc("run prefix as file name", e))?;
        Ok(config)
    }
}

/// The nodes of `config`'s prefix, dead or alive (`None`: they cannot be listed).
fn node_count(config: &Config) -> Option<usize> {
    let mut n = 0;
    Node::<Svc>::list(config, |_| {
        n += 1;
        CallbackProgression::Continue
    })
    .ok()?;
    Some(n)
}

/// The field-carrying streams (docs/design.md stream table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stream {
    FluidGrid,
    FluidFields,
    ParticleFeedback,
    ParticleState,
    /// The particle side's bed statistics (z_b, q).
    BedStats,
    /// The fluid side's bed statistics (z_b from φ, τ_xz, u and w there).
    FluidBed,
}

impl Stream {
    pub const ALL: [Stream; 6] = [
        Stream::FluidGrid,
        Stream::FluidFields,
        Stream::ParticleFeedback,
        Stream::ParticleState,
        Stream::BedStats,
        Stream::FluidBed,
    ];

    /// The service (and MCAP topic) name.
    pub const fn name(self) -> &'static str {
        match self {
            Stream::FluidGrid => "fluid/grid",
            Stream::FluidFields => "fluid/fields",
            Stream::ParticleFeedback => "particle/feedback",
            Stream::ParticleState => "particle/state",
            Stream::BedStats => "bed/stats",
            Stream::FluidBed => "bed/fluid",
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        Stream::ALL.into_iter().find(|x| x.name() == s)
    }

    /// The process that publishes it.
    pub const fn publisher(self) -> Role {
        match self {
            Stream::FluidGrid | Stream::FluidFields | Stream::FluidBed => Role::Fluid,
            _ => Role::Particle,
        }
    }
}

/// Who an event wakes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    Coupler,
    Solver(Role),
}

impl Wake {
    fn name(self) -> String {
        match self {
            Wake::Coupler => "wake/coupler".into(),
            Wake::Solver(r) => format!("wake/{}", r.name()),
        }
    }
}

/// Samples a subscriber may hold / queue. Two of each lets a solver keep the sample it works
/// on while the next one arrives (parallel scheme).
const BUFFER: usize = 2;
const BORROWED: usize = 2;

/// One process's view of a run: a node under the run prefix, and builders for every service.
pub struct Endpoint {
    node: Node<Svc>,
    prefix: RunPrefix,
    attributes: (String, String),
}

impl std::fmt::Debug for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Endpoint").field("prefix", &self.prefix).finish()
    }
}

const KEY_SCHEMA: &str = "bedload.schema_version";
const KEY_SCENE: &str = "bedload.scene_hash";

impl Endpoint {
    /// Joins (or, for the coupler, creates) the run `prefix`. `scene_hash` is checked against
    /// the services' attributes: a process from another build or scene fails to connect.
    pub fn join(prefix: &RunPrefix, node_name: &str, scene_hash: u64) -> Result<Self, TransportError> {
        let config = prefix.config()?;
        let name = NodeName::new(node_name).map_err(|e| TransportError::ipc("node name", e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Svc>()
            .map_err(|e| TransportError::ipc("create node", e))?;
        Ok(Self {
            node,
            prefix: prefix.clone(),
            attributes: (schemas::SCHEMA_VERSION.to_string(), format!("{scene_hash:016x}")),
        })
    }

    pub fn prefix(&self) -> &RunPrefix {
        &self.prefix
    }

    pub fn node(&self) -> &Node<Svc> {
        &self.node
    }

    /// `false` once a termination signal arrived (NOTES trap 8).
    pub fn alive(&self) -> bool {
        self.node.wait(std::time::Duration::ZERO).is_ok()
    }

    fn verifier(&self) -> Result<AttributeVerifier, TransportError> {
        let kv = |k: &str, v: &str| -> Result<(AttributeKey, AttributeValue), TransportError> {
            Ok((
                k.try_into().map_err(|e| TransportError::ipc("attribute key", e))?,
                v.try_into().map_err(|e| TransportError::ipc("attribute value", e))?,
            ))
        };
        let (k1, v1) = kv(KEY_SCHEMA, &self.attributes.0)?;
        let (k2, v2) = kv(KEY_SCENE, &self.attributes.1)?;
        AttributeVerifier::new()
            .require(&k1, &v1)
            .and_then(|a| a.require(&k2, &v2))
            .map_err(|e| TransportError::ipc("attributes", e))
    }

    fn service_name(&self, name: &str) -> Result<ServiceName, TransportError> {
        ServiceName::new(name).map_err(|e| TransportError::ipc(format!("service name {name}"), e))
    }

    fn mismatch(&self, what: &str, e: impl std::fmt::Debug) -> TransportError {
        let detail = format!("{e:?}");
        if detail.contains("Attribute") || detail.contains("Incompatible") {
            TransportError::protocol(format!(
                "service `{what}` of run `{}` belongs to another build or scene (this process: schema {}, scene {}): {detail}",
                self.prefix.as_str(),
                self.attributes.0,
                self.attributes.1
            ))
        } else {
            TransportError::ipc(format!("open service {what}"), detail)
        }
    }

    /// A field stream. Every process builds it here, so the first creator's QoS is everyone's.
    pub fn field_service(&self, stream: Stream) -> Result<FieldService, TransportError> {
        self.node
            .service_builder(&self.service_name(stream.name())?)
            .publish_subscribe::<[f64]>()
            .user_header::<FieldHeader>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(BUFFER)
            .subscriber_max_borrowed_samples(BORROWED)
            .history_size(0)
            .max_publishers(1)
            .max_subscribers(2)
            .max_nodes(4)
            .open_or_create_with_attributes(&self.verifier()?)
            .map_err(|e| self.mismatch(stream.name(), e))
    }

    pub fn control_service(&self) -> Result<ControlService, TransportError> {
        self.node
            .service_builder(&self.service_name("control")?)
            .publish_subscribe::<Control>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(4)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .max_publishers(1)
            .max_subscribers(3)
            .max_nodes(4)
            .open_or_create_with_attributes(&self.verifier()?)
            .map_err(|e| self.mismatch("control", e))
    }

    pub fn status_service(&self, role: Role) -> Result<StatusService, TransportError> {
        let name = format!("status/{}", role.name());
        self.node
            .service_builder(&self.service_name(&name)?)
            .publish_subscribe::<Status>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(8)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .max_publishers(1)
            .max_subscribers(2)
            .max_nodes(4)
            .open_or_create_with_attributes(&self.verifier()?)
            .map_err(|e| self.mismatch(&name, e))
    }

    pub fn wake_service(&self, who: Wake) -> Result<EventService, TransportError> {
        let name = who.name();
        self.node
            .service_builder(&self.service_name(&name)?)
            .event()
            .max_notifiers(4)
            .max_listeners(1)
            .max_nodes(4)
            .open_or_create_with_attributes(&self.verifier()?)
            .map_err(|e| self.mismatch(&name, e))
    }
}
