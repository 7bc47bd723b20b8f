//! JSON Schemas (draft 2020-12) of the recorded JSON channels, `control` and `status/<role>`
//! (docs/design.md, "Recording and replay"): the schema record of each channel, so that MCAP
//! viewers (Foxglove's plot panel) list every value by name, type and unit.

use schemas::diagnostics::Described;
use schemas::solver::Role;
use serde_json::{Value, json};

const DRAFT: &str = "https://json-schema.org/draft/2020-12/schema";

/// Schema name of the `control` channel.
pub const CONTROL: &str = "bedload.Control";

/// Schema name of a role's `status/<role>` channel.
pub fn status_name(role: Role) -> String {
    format!("bedload.Status.{role}")
}

fn integer(description: &str) -> Value {
    json!({"type": "integer", "minimum": 0, "description": description})
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

/// The `control` message ([`crate::plane::control_json`]).
pub fn control() -> Value {
    json!({
        "$schema": DRAFT,
        "title": CONTROL,
        "description": "A command of the coupler to the solvers (docs/design.md, \"Handshake\").",
        "type": "object",
        "properties": {
            "command": {"enum": ["init", "advance", "checkpoint", "stop"], "description": "what the solvers do"},
            "targets": integer("the solvers addressed: bit 1 << role (fluid 0, particle 1)"),
            "flags": integer("bit 1: publish particle/state after it; bit 2: publish bed/stats"),
            "step": integer("the step being taken (advance) or the current step"),
            "input_step": integer("the step the peer's input sample carries for this advance"),
            "time": number("simulated time at the start of the step [H/U_tau]"),
            "dt": number("the step's length, 0 unless advance [H/U_tau]"),
        },
        "required": ["command", "targets", "flags", "step", "input_step", "time", "dt"],
        "additionalProperties": false,
    })
}

/// The `status/<role>` message ([`crate::plane::status_json`]) with `slots`, the diagnostics
/// the solver described in its `Ready` status.
pub fn status(role: Role, slots: &[Described]) -> Value {
    let diagnostics: serde_json::Map<String, Value> =
        slots.iter().map(|d| (d.name.clone(), number(&format!("{} [{}]", d.description, d.unit)))).collect();
    json!({
        "$schema": DRAFT,
        "title": status_name(role),
        "description": format!("What the {role} solver reports after each command (docs/design.md, \"Diagnostics\")."),
        "type": "object",
        "properties": {
            "kind": {"enum": ["ready", "done", "error", "stopped"], "description": "ready at set-up, done after a command"},
            "role": {"const": role.name()},
            "step": integer("the step the solver's state is at"),
            "solve_seconds": number("wall time the solver spent on the command [s]"),
            "diagnostics": {
                "type": "object",
                "description": "the solver's per-step values (all 0 except after an advance)",
                "properties": diagnostics,
                "additionalProperties": number("a slot the solver did not describe"),
            },
            "error": {
                "type": "object",
                "description": "only in an error status",
                "properties": {
                    "quantity": {"type": "string", "description": "the field or quantity at fault"},
                    "index": integer("its node or particle index (18446744073709551615: none)"),
                    "value": {"type": ["number", "null"], "description": "its value (null: not finite)"},
                    "message": {"type": "string"},
                },
                "required": ["quantity", "index", "value", "message"],
            },
        },
        "required": ["kind", "role", "step", "solve_seconds", "diagnostics"],
        "additionalProperties": false,
    })
}
