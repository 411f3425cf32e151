//! The recorded closed-loop episodes as an MCAP file (JSON messages with JSON-schema
//! channels, uncompressed), which Foxglove opens: per system, method and controller the
//! topics `…/state`, `…/latent`, `…/input`, `…/packet` and `…/robustness` (the online
//! monitor's interval for the system's rule at time 0, final once the window has passed).

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use serde_json::json;
use slk_stl::{Monitor, Params};

use crate::error::{Error, Result};
use crate::experiment::UnitResult;
use crate::output::controller_name;
use crate::output::write_atomic;
use slk_loop::EpisodeLog;

/// The five message kinds: (topic suffix, schema name, JSON schema).
pub const SCHEMAS: [(&str, &str, &str); 5] = [
    (
        "state",
        "slk.State",
        r#"{"type":"object","title":"slk.State","description":"True plant state x_k","properties":{"k":{"type":"integer"},"p":{"type":"number","description":"cart position (m)"},"v":{"type":"number","description":"cart velocity (m/s)"},"theta":{"type":"number","description":"pole angle (rad)"},"omega":{"type":"number","description":"pole rate (rad/s)"}},"required":["k","p","v","theta","omega"]}"#,
    ),
    (
        "latent",
        "slk.Latent",
        r#"{"type":"object","title":"slk.Latent","description":"The controller's estimate after the uplink: the latent z for latent models, the state for the full-state floor","properties":{"k":{"type":"integer"},"z":{"type":"array","items":{"type":"number"}}},"required":["k","z"]}"#,
    ),
    (
        "input",
        "slk.Input",
        r#"{"type":"object","title":"slk.Input","description":"Commanded and applied force (N)","properties":{"k":{"type":"integer"},"commanded":{"type":"number"},"applied":{"type":"number"}},"required":["k","commanded","applied"]}"#,
    ),
    (
        "packet",
        "slk.Packet",
        r#"{"type":"object","title":"slk.Packet","description":"Whether the uplink (sensor to controller) and downlink (controller to actuator) packets of step k arrived","properties":{"k":{"type":"integer"},"uplink":{"type":"boolean"},"downlink":{"type":"boolean"}},"required":["k","uplink","downlink"]}"#,
    ),
    (
        "robustness",
        "slk.Robustness",
        r#"{"type":"object","title":"slk.Robustness","description":"Robustness of the system's rule at time 0 as known after sample k: an interval until final","properties":{"k":{"type":"integer"},"lower":{"type":"number"},"upper":{"type":"number"},"final":{"type":"boolean"}},"required":["k","lower","upper","final"]}"#,
    ),
];

fn mcap_err(e: mcap::McapError) -> Error {
    Error::Mcap(e)
}

/// Writes the recorded episodes of `unit` to `path`; returns (topic, messages) per channel.
pub fn write_episodes(path: &Path, unit: &UnitResult, sampling_period_s: f64) -> Result<Vec<(String, u64)>> {
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .profile("")
        .create(Cursor::new(Vec::new()))
        .map_err(mcap_err)?;
    let mut schema_ids = Vec::new();
    for (_, name, schema) in SCHEMAS {
        schema_ids.push(w.add_schema(name, "jsonschema", schema.as_bytes()).map_err(mcap_err)?);
    }
    let mut counts = Vec::new();
    let dt_ns = (sampling_period_s * 1e9).round() as u64;
    for s in &unit.systems {
        let rule = slk_stl::parse(&s.rule)?;
        for c in &s.control {
            let Some(log) = &c.summary.episode else { continue };
            let base =
                format!("/system{}/{}/{}", s.system, c.method.name(), controller_name(c.summary.controller));
            let mut meta = BTreeMap::new();
            meta.insert("unit".to_string(), unit.unit.name());
            meta.insert("score".to_string(), format!("{}", c.summary.score));
            let mut ids = Vec::new();
            for (i, (suffix, _, _)) in SCHEMAS.iter().enumerate() {
                ids.push(
                    w.add_channel(schema_ids[i], &format!("{base}/{suffix}"), "json", &meta)
                        .map_err(mcap_err)?,
                );
            }
            let mut n = [0u64; 5];
            for (kind, k, msg) in messages(log, &rule)? {
                let header = mcap::records::MessageHeader {
                    channel_id: ids[kind],
                    sequence: n[kind] as u32,
                    log_time: k as u64 * dt_ns,
                    publish_time: k as u64 * dt_ns,
                };
                let bytes = serde_json::to_vec(&msg).expect("JSON values serialise");
                w.write_to_known_channel(&header, &bytes).map_err(mcap_err)?;
                n[kind] += 1;
            }
            for (i, (suffix, _, _)) in SCHEMAS.iter().enumerate() {
                counts.push((format!("{base}/{suffix}"), n[i]));
            }
        }
    }
    w.finish().map_err(mcap_err)?;
    let bytes = w.into_inner().into_inner();
    write_atomic(path, &bytes)?;
    Ok(counts)
}

/// (schema index, step, message) of one episode in time order.
fn messages(log: &EpisodeLog, rule: &slk_stl::Formula) -> Result<Vec<(usize, usize, serde_json::Value)>> {
    let mut out = Vec::new();
    let mut monitor = Monitor::new(rule, &crate::config::RULE_SIGNALS, &Params::new())?;
    let mut final_sent = false;
    for (k, x) in log.states.iter().enumerate() {
        out.push((0, k, json!({"k": k, "p": x[0], "v": x[1], "theta": x[2], "omega": x[3]})));
        if k < log.commanded.len() {
            out.push((1, k, json!({"k": k, "z": log.estimates[k]})));
            out.push((2, k, json!({"k": k, "commanded": log.commanded[k], "applied": log.applied[k]})));
            out.push((3, k, json!({"k": k, "uplink": log.uplink[k], "downlink": log.downlink[k]})));
        }
        if !final_sent {
            monitor.push(x)?;
            if let Some(&v) = monitor.values().first() {
                out.push((4, k, json!({"k": k, "lower": v, "upper": v, "final": true})));
                final_sent = true;
            } else if let Some((0, (lo, hi))) = monitor.pending() {
                // Unbounded ends are sent as ±1e300 (JSON has no infinity).
                let (lo, hi) = (lo.max(-1e300), hi.min(1e300));
                out.push((4, k, json!({"k": k, "lower": lo, "upper": hi, "final": false})));
            }
        }
    }
    Ok(out)
}
