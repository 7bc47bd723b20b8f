//! The bedload coupler: scene files, the solver processes and the handshake between them,
//! MCAP recording and replay, and the analysis of recordings (docs/design.md).

pub mod cli;
pub mod explain;
pub mod handshake;
pub mod initial_field;
pub mod json_schema;
pub mod migrate;
pub mod plane;
pub mod post;
pub mod record;
pub mod replay;
pub mod scan;
pub mod scene;
pub mod solvers;
pub mod supervise;
pub mod verify;

use std::collections::BTreeMap;

/// Git commit of this build (from the build script; `unknown` outside a git checkout).
pub const GIT_COMMIT: &str = env!("BEDLOAD_GIT_COMMIT");

/// The `bedload` metadata record of every recording: effective scene, versions, commit.
pub fn metadata(scene: &scene::Scene) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("scene".to_string(), scene.to_toml()),
        ("scene_hash".to_string(), format!("{:016x}", scene.hash())),
        ("schema_version".to_string(), schemas::SCHEMA_VERSION.to_string()),
        ("git_commit".to_string(), GIT_COMMIT.to_string()),
        (
            "crate_versions".to_string(),
            format!(
                "bedload {} (schemas, transport, fluid-proc, particle-proc, coupler); iceoryx2 0.10; mcap 0.26",
                env!("CARGO_PKG_VERSION")
            ),
        ),
    ])
}
