//! The schemas of what the lab sends: the JSON bodies of the REST responses and the
//! WebSocket's messages (its text events and replies, the binary frame's JSON header, the
//! commands it reads), as OpenAPI 3.0 components of [`super::openapi::document`].
//!
//! Every field the server writes is listed and required (serde writes every field, `null`
//! for an absent option); objects stay open to fields added later. JSON has no NaN: serde
//! writes a non-finite number as `null`, so a measured figure that may be undefined (a fit
//! that found no ring, a mean of no values, a standard error of one) is a nullable number
//! ([`fig`]), while clocks, counters and configuration are plain numbers. The tests check
//! the server against these: schemathesis' response-conformance check on every REST answer
//! (`tests/contract.rs`), and every WebSocket message and finished knock, mode and scan the
//! server tests receive (`tests/server.rs`).

use serde_json::{json, Map, Value};

/// A number [the unit the field's documentation gives].
fn num() -> Value {
    json!({"type": "number"})
}

/// A measured figure: a number, or `null` where it is undefined (NaN on the server).
fn fig() -> Value {
    json!({"type": "number", "nullable": true})
}

/// A count or an id.
fn count() -> Value {
    json!({"type": "integer", "minimum": 0})
}

fn boolean() -> Value {
    json!({"type": "boolean"})
}

fn text() -> Value {
    json!({"type": "string"})
}

/// `v`, or `null`.
fn maybe(v: Value) -> Value {
    if v.get("$ref").is_some() {
        // a `$ref`'s siblings are ignored in OpenAPI 3.0
        json!({"nullable": true, "allOf": [v]})
    } else {
        let mut v = v;
        v["nullable"] = json!(true);
        v
    }
}

fn list(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

/// An array of exactly `n`.
fn tuple(items: Value, n: usize) -> Value {
    json!({"type": "array", "items": items, "minItems": n, "maxItems": n})
}

/// The component `name`.
pub(crate) fn r(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
}

/// An object with every one of `fields`, required.
fn obj(fields: &[(&str, Value)]) -> Value {
    let mut props = Map::new();
    for (k, v) in fields {
        props.insert((*k).into(), v.clone());
    }
    let required: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
    json!({"type": "object", "required": required, "properties": props})
}

/// `obj(fields)` with a constant string `tag` = `value` (a tagged enum's variant).
fn variant(tag: &str, value: &str, fields: &[(&str, Value)]) -> Value {
    let mut all = vec![(tag, json!({"type": "string", "enum": [value]}))];
    all.extend(fields.iter().cloned());
    obj(&all)
}

fn form() -> Value {
    json!({"type": "string", "enum": ["compressive", "sin"]})
}

fn mean_se() -> Value {
    obj(&[("mean", fig()), ("se", fig())])
}

/// The components: every schema by name.
pub(crate) fn components() -> Map<String, Value> {
    let mut c = Map::new();
    let mut put = |name: &str, v: Value| {
        c.insert(name.into(), v);
    };
    put(
        "Error",
        json!({"type": "object", "required": ["error"], "properties": {"error": {"type": "string"}}}),
    );
    put(
        "PlateSample",
        obj(&[
            ("t", num()),
            ("x_top", num()),
            ("y_top", num()),
            ("z_top", num()),
            ("lz", num()),
            ("v_top_x", num()),
            ("tether_x", num()),
            ("spring_force", num()),
            ("mu_eff", num()),
            ("kinetic_energy", num()),
            ("pressure", num()),
        ]),
    );
    put(
        "Slip",
        obj(&[
            ("t_start", num()),
            ("t_end", num()),
            ("duration", num()),
            ("dx", num()),
            ("d_force", num()),
            ("d_mu", num()),
            ("mu_start", num()),
            ("v_max", num()),
            (
                "class",
                json!({"type": "string", "enum": ["failure", "micro"]}),
            ),
        ]),
    );
    put(
        "Perturbation",
        obj(&[
            ("enabled", boolean()),
            ("form", form()),
            ("amplitude", num()),
            ("amplitude_now", num()),
            ("omega", num()),
            ("omega_over_pi", num()),
            ("pressure_factor", num()),
        ]),
    );
    put(
        "StateInfo",
        obj(&[
            ("running", boolean()),
            ("t", num()),
            ("step", count()),
            ("plate", r("PlateSample")),
            ("perturbation", r("Perturbation")),
            ("omega_af", num()),
            ("omega_af_over_pi", num()),
            ("omega_ring", maybe(num())),
            ("omega_ring_se", maybe(num())),
            ("last_slip", maybe(r("Slip"))),
            ("slip_in_progress_since", maybe(num())),
            ("slip_count", count()),
            ("slips", list(r("Slip"))),
            ("failure_count", count()),
            ("failure_in_progress_since", maybe(num())),
            ("failures", list(r("Slip"))),
            (
                "preparation",
                maybe(obj(&[
                    ("seed", count()),
                    ("steps_done", count()),
                    ("steps_total", count()),
                ])),
            ),
            ("recording", maybe(text())),
            ("recording_checkpoints", count()),
            ("recording_errors", count()),
            ("real_time_factor", maybe(num())),
            ("sim_rate", fig()),
            ("spectra_running", count()),
            ("preset", maybe(text())),
            ("preset_model", maybe(text())),
            ("spectra_along_every", maybe(num())),
            ("spectra_along_skipped", count()),
            (
                "config",
                obj(&[
                    ("n_grains", count()),
                    ("lx", num()),
                    ("ly", num()),
                    ("kn", num()),
                    ("mu", num()),
                    ("gamma_n", num()),
                    ("dt", num()),
                    ("drive_velocity", num()),
                    ("spring_k", num()),
                    ("pressure", num()),
                    ("seed", count()),
                ]),
            ),
            (
                "classes",
                maybe(obj(&[
                    ("rattler_fraction", fig()),
                    ("backbone_kinetic_energy", fig()),
                    ("rattler_kinetic_energy", fig()),
                ])),
            ),
        ]),
    );
    put(
        "Spectrum",
        obj(&[
            ("t", num()),
            ("omega", list(num())),
            ("c_hat", list(fig())),
            ("bin_sum", fig()),
            ("omega_star", fig()),
            ("peak", fig()),
            ("omega_af", num()),
            ("correlation", list(fig())),
            ("sample_dt", num()),
            ("kinetic_energy", fig()),
        ]),
    );
    put(
        "SpectrumStarted",
        obj(&[("id", count()), ("t", num()), ("window", num())]),
    );
    put(
        "SpectraAlong",
        obj(&[
            ("bin_width", num()),
            ("bins", tuple(count(), 3)),
            ("modal_bin", count()),
            ("skipped", count()),
            (
                "points",
                list(obj(&[
                    ("t", num()),
                    ("omega_star", fig()),
                    ("omega_af", num()),
                    ("c_hat", tuple(fig(), 5)),
                ])),
            ),
        ]),
    );
    put(
        "History",
        obj(&[
            ("from", count()),
            ("samples", list(r("PlateSample"))),
            ("sigma", list(tuple(fig(), 2))),
        ]),
    );
    put(
        "Geometry",
        obj(&[
            ("lx", num()),
            ("ly", num()),
            ("n_grains", count()),
            ("grain_radii", list(num())),
            ("plate_radius", num()),
            ("bottom", list(tuple(num(), 3))),
            ("top_offsets", list(tuple(num(), 3))),
            ("bottom_face_z", num()),
            ("top_face_offset", num()),
        ]),
    );
    put(
        "Clock",
        obj(&[
            ("t", num()),
            ("step", count()),
            ("seq", count()),
            ("running", boolean()),
        ]),
    );
    put(
        "Presets",
        list(obj(&[
            ("name", text()),
            ("summary", text()),
            ("slips_per_1000", maybe(num())),
            ("failures_per_1000", maybe(num())),
        ])),
    );
    let copy = obj(&[
        ("time_to_slip", fig()),
        ("censored", boolean()),
        ("mu", fig()),
        ("theta", fig()),
        ("sigma", fig()),
        ("normal_gain", fig()),
    ]);
    put(
        "ScanStatus",
        obj(&[
            ("id", count()),
            ("running", boolean()),
            ("done", count()),
            ("total", count()),
            ("started_at", num()),
            (
                "request",
                obj(&[
                    ("states", count()),
                    ("every", num()),
                    ("omega_from", num()),
                    ("omega_to", num()),
                    ("omegas", count()),
                    ("forms", list(form())),
                    ("amplitude", num()),
                    ("horizon", num()),
                    ("window", num()),
                ]),
            ),
            (
                "result",
                maybe(obj(&[
                    (
                        "options",
                        obj(&[
                            ("states", count()),
                            ("every", num()),
                            ("omegas", list(num())),
                            ("forms", list(form())),
                            ("amplitude", num()),
                            ("horizon", num()),
                            ("window", num()),
                            ("jobs", count()),
                        ]),
                    ),
                    ("state_times", list(num())),
                    ("omega_af", num()),
                    ("omega_ring", maybe(num())),
                    ("reference", list(copy)),
                    (
                        "points",
                        list(obj(&[
                            ("form", form()),
                            ("omega", num()),
                            ("time_to_slip", mean_se()),
                            ("censored", count()),
                            ("d_mu", mean_se()),
                            ("d_theta", mean_se()),
                            ("d_sigma", mean_se()),
                            ("normal_gain", mean_se()),
                            ("normal_floor", mean_se()),
                        ])),
                    ),
                ])),
            ),
            ("ended", maybe(text())),
        ]),
    );
    put(
        "KnockStatus",
        obj(&[
            ("id", count()),
            ("running", boolean()),
            ("followed", num()),
            ("horizon", num()),
            ("started_at", num()),
            (
                "request",
                obj(&[
                    (
                        "form",
                        json!({"type": "string", "enum": ["plate-vz", "plate-vx", "pressure-step", "pressure-pulse"]}),
                    ),
                    ("size", num()),
                    ("horizon", num()),
                ]),
            ),
            (
                "result",
                maybe(obj(&[
                    ("t", num()),
                    ("knock", text()),
                    ("slipping", boolean()),
                    ("omega_af", num()),
                    ("omega_ring", maybe(num())),
                    ("gamma", maybe(num())),
                    ("q", maybe(num())),
                    ("amplitude", maybe(num())),
                    ("residual", fig()),
                    ("fit_from", num()),
                    ("load", num()),
                    ("ring_every", num()),
                    ("ring", list(fig())),
                    ("spectrum_omega", list(num())),
                    ("spectrum_power", list(fig())),
                    (
                        "linearity",
                        obj(&[
                            ("contacts_before", count()),
                            ("contacts_changed", count()),
                            ("sliding_before", fig()),
                            ("sliding_after", fig()),
                            ("max_relative_force", fig()),
                        ]),
                    ),
                    ("clean", boolean()),
                    ("perturbation_removed", maybe(num())),
                ])),
            ),
            ("current_run", boolean()),
            ("ended", maybe(text())),
        ]),
    );
    put(
        "ModePhase",
        json!({"oneOf": [
            variant("name", "finding_stick", &[]),
            variant("name", "network", &[]),
            variant("name", "solving", &[("dofs", count())]),
            variant("name", "projecting", &[]),
        ]}),
    );
    let which = json!({"type": "string", "enum": ["excited", "plate"]});
    put(
        "ModeStatus",
        obj(&[
            ("id", count()),
            ("running", boolean()),
            ("cancelling", boolean()),
            ("phase", maybe(r("ModePhase"))),
            ("elapsed_s", num()),
            ("started_at", num()),
            ("current_run", boolean()),
            ("request", obj(&[("which", which.clone())])),
            (
                "result",
                maybe(obj(&[
                    ("which", which),
                    ("t", num()),
                    ("copied_at", num()),
                    (
                        "mode",
                        obj(&[
                            ("index", count()),
                            ("omega", num()),
                            ("participation_ratio", fig()),
                            ("z_polarisation", fig()),
                            ("plate_participation", fig()),
                            ("gamma", fig()),
                            ("zeta", fig()),
                            ("excitation", fig()),
                        ]),
                    ),
                    ("q", maybe(num())),
                    ("omega_af", num()),
                    ("dofs_solved", count()),
                    ("zero_modes", count()),
                    ("unstable_modes", count()),
                    ("solve_s", num()),
                    ("positions", list(num())),
                    ("shape", list(num())),
                    ("plate_shape", tuple(num(), 3)),
                    ("plate_position", tuple(num(), 3)),
                ])),
            ),
            ("ended", maybe(text())),
        ]),
    );
    put(
        "SongView",
        obj(&[
            ("window", num()),
            ("hop", num()),
            ("d_omega", num()),
            ("span", num()),
            ("omega_ring", maybe(num())),
            ("omega_ring_source", maybe(text())),
            (
                "windows",
                list(obj(&[
                    ("t", num()),
                    ("power", list(fig())),
                    ("share", maybe(num())),
                    ("amplitude", maybe(num())),
                    ("omega_ring", maybe(num())),
                    ("driven_at", maybe(num())),
                ])),
            ),
        ]),
    );
    let failure_seen = obj(&[
        ("t_start", num()),
        ("after_branch", num()),
        ("mu_start", num()),
        ("dx", num()),
        ("d_mu", num()),
        ("duration", num()),
        ("micro_before", count()),
    ]);
    let copy_outcome = json!({"type": "object", "required": ["spec", "failure", "perturbation_end", "during_perturbation", "delay", "next", "next_censored", "ran"], "properties": {
        "spec": {"type": "object", "required": ["kind", "follow"], "properties": {
            "kind": {"type": "string", "enum": ["control", "null", "perturbed", "pressure_step"]},
            "follow": count()}},
        "failure": maybe(failure_seen.clone()),
        "perturbation_end": maybe(num()),
        "during_perturbation": maybe(boolean()),
        "delay": maybe(num()),
        "next": list(failure_seen),
        "next_censored": boolean(),
        "ran": num()
    }});
    put(
        "TwinsStatus",
        obj(&[
            ("id", count()),
            ("running", boolean()),
            ("followed", num()),
            ("horizon", num()),
            ("started_at", num()),
            (
                "request",
                obj(&[
                    ("omega", maybe(num())),
                    ("amplitude", num()),
                    ("form", form()),
                    (
                        "shape",
                        json!({"type": "string", "enum": ["sustained", "transient"]}),
                    ),
                    ("periods", num()),
                    ("null_twins", count()),
                    ("horizon", num()),
                ]),
            ),
            ("omega", num()),
            (
                "series",
                list(obj(&[
                    ("name", text()),
                    ("t", list(num())),
                    ("x", list(num())),
                    ("mu", list(num())),
                    ("failed_at", maybe(num())),
                ])),
            ),
            (
                "result",
                maybe(obj(&[
                    ("t", num()),
                    ("omega", num()),
                    ("shaken", copy_outcome.clone()),
                    ("left_alone", copy_outcome.clone()),
                    ("nulls", list(copy_outcome)),
                    ("advance", maybe(num())),
                    ("null_spread", maybe(num())),
                    ("beyond_null", boolean()),
                    ("text", text()),
                ])),
            ),
            ("current_run", boolean()),
            ("ended", maybe(text())),
        ]),
    );
    // the WebSocket
    put(
        "WsFrameHeader",
        obj(&[
            ("seq", count()),
            ("running", boolean()),
            ("t", num()),
            ("step", count()),
            ("plate", r("PlateSample")),
            ("recent_from", count()),
            ("recent", list(r("PlateSample"))),
            (
                "seismogram",
                list(obj(&[
                    ("t", num()),
                    ("bottom_normal", num()),
                    ("top_normal", num()),
                ])),
            ),
            ("perturbation", r("Perturbation")),
            (
                "response",
                maybe(obj(&[
                    ("omega", num()),
                    ("form", form()),
                    ("amplitude", num()),
                    ("periods", count()),
                    ("periods_wanted", count()),
                    ("gain", maybe(num())),
                    ("gain_se", maybe(num())),
                    ("floor", maybe(num())),
                    ("floor_periods", count()),
                    ("settling", boolean()),
                ])),
            ),
            ("omega_af", num()),
            ("slipping", boolean()),
            ("failing", boolean()),
            (
                "angles",
                obj(&[
                    ("bin_deg", num()),
                    ("p_theta", list(fig())),
                    ("mean", fig()),
                    ("sigma", fig()),
                    ("std_dev", fig()),
                    ("count", count()),
                ]),
            ),
            ("top_plate", tuple(num(), 3)),
            ("classes_provisional", boolean()),
            ("spectrum_id", count()),
            ("sim_rate", fig()),
            ("real_time_factor", maybe(num())),
            ("n", count()),
        ]),
    );
    put(
        "WsEvent",
        json!({"oneOf": [
            variant("event", "slip_start", &[("t", num())]),
            variant("event", "failure_start", &[("t_start", num()), ("t", num())]),
            variant("event", "slip_end", &[("slip", r("Slip"))]),
            variant("event", "spectrum_done", &[("id", count()), ("spectrum", r("Spectrum"))]),
            variant("event", "state", &[("what", text()), ("t", num())]),
            variant("event", "error", &[("message", text())]),
            variant("event", "scan_progress", &[("id", count()), ("done", count()), ("total", count())]),
            variant("event", "scan_ended", &[("status", r("ScanStatus"))]),
            variant("event", "twins_progress", &[("id", count()), ("followed", num()), ("horizon", num())]),
            variant("event", "twins_ended", &[("status", r("TwinsStatus"))]),
            variant("event", "knock_progress", &[("id", count()), ("followed", num()), ("horizon", num())]),
            variant("event", "knock_ended", &[("status", r("KnockStatus"))]),
            variant("event", "mode_progress", &[("id", count()), ("phase", r("ModePhase")), ("elapsed_s", num())]),
            variant("event", "mode_ended", &[("status", r("ModeStatus"))]),
            variant("event", "lagged", &[("skipped", count())]),
        ]}),
    );
    put(
        "WsReply",
        json!({"type": "object", "required": ["reply_to", "ok"], "properties": {
            "reply_to": {"type": "integer", "minimum": 0, "nullable": true, "description": "the command's `id` (null: none, or a message that was no command)"},
            "ok": {"type": "boolean"},
            "state": r("StateInfo"),
            "spectrum_id": count(),
            "t": num(),
            "error": text(),
            "status": {"type": "integer", "description": "the HTTP status the same request would have had"}
        }}),
    );
    put(
        "WsServerText",
        json!({"description": "a text message from the server: an event (or `lagged`: this client missed `skipped` events) or the reply to a command", "oneOf": [r("WsEvent"), r("WsReply")]}),
    );
    let id = ("id", maybe(count()));
    let cmd = |name: &str, more: &[(&str, Value)]| {
        let mut props = Map::new();
        props.insert("cmd".into(), json!({"type": "string", "enum": [name]}));
        props.insert(id.0.into(), id.1.clone());
        let mut required = vec!["cmd".to_string()];
        for (k, v) in more {
            props.insert((*k).into(), v.clone());
        }
        if name == "perturb" {
            required.push("amplitude".into());
        }
        json!({"type": "object", "required": required, "properties": props, "additionalProperties": false})
    };
    put(
        "WsCommand",
        json!({"description": "a command a client sends as text; the reply carries its `id`", "oneOf": [
            cmd("start", &[]),
            cmd("pause", &[]),
            cmd("state", &[]),
            cmd("stop_perturb", &[]),
            cmd("spectrum", &[]),
            cmd("perturb", &[
                ("amplitude", json!({"type": "number", "minimum": 0, "maximum": 0.2})),
                ("omega", json!({"type": "number", "nullable": true, "minimum": 0, "exclusiveMinimum": true, "maximum": 100})),
                ("form", maybe(form())),
            ]),
            cmd("speed", &[("real_time_factor", json!({"type": "number", "nullable": true, "minimum": 0.01, "maximum": 10000}))]),
        ]}),
    );
    c
}
