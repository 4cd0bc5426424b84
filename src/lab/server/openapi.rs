//! The OpenAPI 3 document of the REST API, served at `/api/openapi.json`. The test suite
//! checks that every path listed here is routed and that every routed path is listed.

use super::schemas;
use serde_json::{json, Value};

/// Every (method, path) of the API, as routed.
pub const ROUTES: [(&str, &str); 40] = [
    ("get", "/api/geometry"),
    ("get", "/api/clock"),
    ("get", "/api/presets"),
    ("get", "/api/state"),
    ("post", "/api/start"),
    ("post", "/api/pause"),
    ("post", "/api/reset"),
    ("delete", "/api/reset"),
    ("post", "/api/perturb"),
    ("delete", "/api/perturb"),
    ("get", "/api/snapshot"),
    ("post", "/api/snapshot"),
    ("post", "/api/spectrum"),
    ("delete", "/api/spectrum"),
    ("get", "/api/spectrum/latest"),
    ("post", "/api/spectra/auto"),
    ("get", "/api/spectra/along"),
    ("get", "/api/scan"),
    ("post", "/api/scan"),
    ("delete", "/api/scan"),
    ("get", "/api/knock"),
    ("post", "/api/knock"),
    ("delete", "/api/knock"),
    ("get", "/api/mode"),
    ("post", "/api/mode"),
    ("delete", "/api/mode"),
    ("get", "/api/twins"),
    ("post", "/api/twins"),
    ("delete", "/api/twins"),
    ("get", "/api/song"),
    ("get", "/api/history"),
    ("post", "/api/speed"),
    ("get", "/api/recording"),
    ("post", "/api/recording/resume"),
    ("get", "/api/openapi.json"),
    ("get", "/api/ws"),
    ("get", "/"),
    ("get", "/guide"),
    ("get", "/guide/"),
    ("get", "/guide/{path}"),
];

fn op(summary: &str, body: Option<Value>, ok: &str) -> Value {
    let mut o = json!({
        "summary": summary,
        "responses": {
            "200": {"description": ok},
            "400": {"description": "bad input", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
        }
    });
    if let Some(b) = body {
        o["requestBody"] = b;
        o["responses"]["415"] = json!({"description": "the body is not sent as application/json", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}});
    }
    o
}

/// A 409 response (the request conflicts with what is going on).
fn conflict(what: &str) -> Value {
    json!({"description": what, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}})
}

fn json_body(schema: Value, required: bool) -> Value {
    json!({"required": required, "content": {"application/json": {"schema": schema}}})
}

/// The `operationId` of an operation: its method and path, e.g. `post_api_spectra_auto`.
pub(crate) fn operation_id(method: &str, path: &str) -> String {
    let p: String = path
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let p = p.trim_matches('_');
    if p.is_empty() {
        format!("{method}_ui")
    } else if path.ends_with('/') {
        format!("{method}_{p}_index")
    } else {
        format!("{method}_{p}")
    }
}

fn name_operations(paths: &mut serde_json::Map<String, Value>) {
    for (path, ops) in paths.iter_mut() {
        if let Some(ops) = ops.as_object_mut() {
            for (method, op) in ops.iter_mut() {
                op["operationId"] = json!(operation_id(method, path));
            }
        }
    }
}

/// What a response lets a client do next (OpenAPI links, which a stateful fuzzer follows),
/// one per line: `METHOD PATH STATUS NAME -> METHOD PATH`, then optionally `| since=EXPR`
/// (the target's `since` parameter) or `| body=EXPR` (its request body). An expression reads a
/// JSON response: `$response.body` of a binary one (the snapshot) cannot be evaluated by every
/// runner (schemathesis' default one parses the body as JSON and errors), so the snapshot's
/// round trip is no link here but a test of its own (`tests/server.rs`).
const LINKS: &str = "
    post /api/start 200 Pause -> post /api/pause
    post /api/start 200 State -> get /api/state
    post /api/pause 200 Start -> post /api/start
    get /api/state 200 Start -> post /api/start
    get /api/state 200 Snapshot -> get /api/snapshot
    post /api/reset 200 State -> get /api/state
    post /api/reset 202 CancelPreparation -> delete /api/reset
    post /api/reset 202 State -> get /api/state
    post /api/perturb 200 StopPerturbation -> delete /api/perturb
    post /api/perturb 200 Spectrum -> post /api/spectrum
    post /api/snapshot 200 Start -> post /api/start
    post /api/spectrum 202 Latest -> get /api/spectrum/latest
    post /api/spectrum 202 Cancel -> delete /api/spectrum
    post /api/spectra/auto 200 Along -> get /api/spectra/along
    post /api/scan 202 Status -> get /api/scan
    post /api/scan 202 Cancel -> delete /api/scan
    post /api/knock 202 Status -> get /api/knock
    post /api/knock 202 Cancel -> delete /api/knock
    post /api/mode 202 Status -> get /api/mode
    post /api/mode 202 Cancel -> delete /api/mode
    post /api/twins 202 Status -> get /api/twins
    post /api/twins 202 Cancel -> delete /api/twins
    get /api/history 200 Next -> get /api/history | since=$response.body#/from
    get /api/presets 200 Reset -> post /api/reset
";

/// The schema of each JSON success response, one per line: `METHOD PATH STATUS SCHEMA`, the
/// schema a component of [`schemas`] (`?`: or `null`).
const RESPONSES: &str = "
    get /api/state 200 StateInfo
    post /api/start 200 StateInfo
    post /api/pause 200 StateInfo
    post /api/reset 200 StateInfo
    post /api/reset 202 StateInfo
    delete /api/reset 200 StateInfo
    post /api/perturb 200 StateInfo
    delete /api/perturb 200 StateInfo
    post /api/snapshot 200 StateInfo
    post /api/spectrum 202 SpectrumStarted
    delete /api/spectrum 200 StateInfo
    get /api/spectrum/latest 200 Spectrum
    post /api/spectra/auto 200 StateInfo
    get /api/spectra/along 200 SpectraAlong
    get /api/scan 200 ScanStatus?
    post /api/scan 202 ScanStatus
    delete /api/scan 200 ScanStatus
    get /api/knock 200 KnockStatus?
    post /api/knock 202 KnockStatus
    delete /api/knock 200 KnockStatus
    get /api/mode 200 ModeStatus?
    post /api/mode 202 ModeStatus
    delete /api/mode 200 ModeStatus
    get /api/twins 200 TwinsStatus?
    post /api/twins 202 TwinsStatus
    delete /api/twins 200 TwinsStatus
    get /api/song 200 SongView
    get /api/history 200 History
    post /api/speed 200 StateInfo
    post /api/recording/resume 200 StateInfo
    get /api/geometry 200 Geometry
    get /api/presets 200 Presets
    get /api/clock 200 Clock
";

/// Give every response of [`RESPONSES`] its schema (the response must be documented).
fn type_responses(paths: &mut serde_json::Map<String, Value>) {
    for line in RESPONSES.lines().filter(|l| !l.trim().is_empty()) {
        let w: Vec<&str> = line.split_whitespace().collect();
        let [method, path, status, schema] = w[..] else {
            panic!("a malformed response line: {line}");
        };
        let Some(response) = paths
            .get_mut(path)
            .and_then(|ops| ops.get_mut(method))
            .and_then(|op| op.get_mut("responses"))
            .and_then(|r| r.get_mut(status))
        else {
            panic!("{method} {path} documents no {status} response");
        };
        let s = match schema.strip_suffix('?') {
            Some(name) => json!({"nullable": true, "allOf": [schemas::r(name)]}),
            None => schemas::r(schema),
        };
        response["content"] = json!({"application/json": {"schema": s}});
    }
}

/// One link of [`LINKS`].
struct Link<'a> {
    method: &'a str,
    path: &'a str,
    status: &'a str,
    name: &'a str,
    to_method: &'a str,
    to_path: &'a str,
    /// What the link sets: `since=EXPR` or `body=EXPR`.
    sets: Option<(&'a str, &'a str)>,
}

fn links() -> impl Iterator<Item = Link<'static>> {
    LINKS.lines().filter(|l| !l.trim().is_empty()).map(|line| {
        let (link, sets) = match line.split_once('|') {
            Some((l, s)) => (l, s.trim().split_once('=')),
            None => (line, None),
        };
        let w: Vec<&str> = link.split_whitespace().collect();
        match w[..] {
            [method, path, status, name, "->", to_method, to_path] => Link {
                method,
                path,
                status,
                name,
                to_method,
                to_path,
                sets,
            },
            _ => panic!("a malformed link: {line}"),
        }
    })
}

fn link_operations(paths: &mut serde_json::Map<String, Value>) {
    for l in links() {
        let Some(response) = paths
            .get_mut(l.path)
            .and_then(|ops| ops.get_mut(l.method))
            .and_then(|op| op.get_mut("responses"))
            .and_then(|r| r.get_mut(l.status))
        else {
            continue;
        };
        let mut link = json!({"operationId": operation_id(l.to_method, l.to_path)});
        match l.sets {
            Some(("body", expr)) => link["requestBody"] = json!(expr),
            Some((param, expr)) => link["parameters"] = json!({ param: expr }),
            None => {}
        }
        response["links"][l.name] = link;
    }
}

/// The document.
pub fn document() -> Value {
    let state = "the lab state (StateInfo: running, t, step, plate, perturbation, omega_af, omega_ring (measured, or null), last_slip, recording, config)";
    let mut paths = serde_json::Map::new();
    paths.insert(
        "/api/state".into(),
        json!({"get": op("Current state", None, state)}),
    );
    paths.insert(
        "/api/start".into(),
        json!({"post": op("Run the simulation", None, state)}),
    );
    paths.insert(
        "/api/pause".into(),
        json!({"post": op("Pause the simulation", None, state)}),
    );
    let mut reset = op(
        "Back to the start state (with `config`: changed parameters). With `seed`: prepare a new start state beside the running simulation (202; progress in the state's `preparation`; the new state replaces the world when done)",
        Some(json_body(json!({"type": "object", "properties": {"seed": {"type": "integer", "minimum": 0}, "config": {"type": "object", "description": "the parameters to change: a partial configuration merged onto the one of the state reset to"}, "preset": {"type": "string", "description": "a name from /api/presets; excludes seed"}}, "additionalProperties": false}), false)),
        state,
    );
    reset["responses"]["202"] =
        json!({"description": "preparation started: the state with `preparation`"});
    reset["responses"]["409"] = conflict("a preparation is already running");
    let mut cancel_reset = op(
        "Cancel the preparation in progress (the world stays)",
        None,
        state,
    );
    cancel_reset["responses"]["409"] = conflict("no preparation is running");
    paths.insert(
        "/api/reset".into(),
        json!({"post": reset, "delete": cancel_reset}),
    );
    paths.insert(
        "/api/perturb".into(),
        json!({
            "post": op(
                "Switch on or change the periodic pressure perturbation (ramped, phase-continuous)",
                Some(json_body(json!({"type": "object", "required": ["amplitude"], "additionalProperties": false, "properties": {
                    "amplitude": {"type": "number", "minimum": 0, "maximum": 0.2, "description": "relative amplitude A"},
                    "omega": {"type": "number", "minimum": 0, "exclusiveMinimum": true, "maximum": 100, "description": "rad per time unit; default ω_AF"},
                    "form": {"type": "string", "enum": ["compressive", "sin"]}}}), true)),
                state),
            "delete": op("Switch the perturbation off (ramped)", None, state)
        }),
    );
    paths.insert(
        "/api/snapshot".into(),
        json!({
            "get": {"summary": "The full state as a .flstate file", "responses": {"200": {"description": "state file", "content": {"application/octet-stream": {}}}}},
            "post": {
                "summary": "Restore a .flstate file (validated first; a bad file changes nothing). One upload at a time, at most 4 MiB",
                "requestBody": {"required": true, "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}},
                "responses": {
                    "200": {"description": state},
                    "400": {"description": "not a valid state file", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}},
                    "409": conflict("another upload is being read"),
                    "413": {"description": "larger than 4 MiB"}
                }
            }
        }),
    );
    let scan_status = "the scan's status (ScanStatus: id, running, done, total, started_at, request, result — the resonance curve once done —, ended)";
    let mut start_scan = op(
        "Start a resonance scan on a copy of the live world, beside the running simulation (one at a time; progress as scan_progress events, the end as scan_ended). Every field has a default; the scan's stepping, copies × horizon + states × every, is at most 10 000 time units",
        Some(json_body(json!({"type": "object", "additionalProperties": false, "properties": {
            "states": {"type": "integer", "minimum": 1, "maximum": 10},
            "every": {"type": "number", "minimum": 1, "maximum": 200},
            "omega_from": {"type": "number", "minimum": 0, "exclusiveMinimum": true, "maximum": 20, "description": "in units of π"},
            "omega_to": {"type": "number", "minimum": 0, "exclusiveMinimum": true, "maximum": 20, "description": "in units of π, ≥ omega_from"},
            "omegas": {"type": "integer", "minimum": 1, "maximum": 24},
            "forms": {"type": "array", "minItems": 1, "maxItems": 2, "uniqueItems": true, "items": {"type": "string", "enum": ["compressive", "sin"]}},
            "amplitude": {"type": "number", "minimum": 0, "maximum": 0.2},
            "horizon": {"type": "number", "minimum": 1, "maximum": 200},
            "window": {"type": "number", "minimum": 0, "exclusiveMinimum": true, "maximum": 200, "description": "≤ horizon"}}}), false)),
        scan_status,
    );
    if let Some(r) = start_scan["responses"].as_object_mut() {
        if let Some(ok) = r.remove("200") {
            r.insert("202".into(), ok);
        }
    }
    start_scan["responses"]["409"] = conflict("a scan is already running");
    let get_scan = op(
        "The resonance scan running, or the last one of this run (null when none has run since the latest reset or restore)",
        None,
        scan_status,
    );
    let mut cancel_scan = op("Cancel the running resonance scan", None, scan_status);
    cancel_scan["responses"]["409"] = conflict("no scan is running");
    paths.insert(
        "/api/scan".into(),
        json!({"post": start_scan, "get": get_scan, "delete": cancel_scan}),
    );
    let knock_status = "the knock's status (KnockStatus: id, running, followed, horizon, started_at, request, result — the ring, its fit (omega_ring, gamma, q, amplitude, residual) and spectrum, Eq. (1)'s omega_af — once done —, ended)";
    let mut start_knock = op(
        "Knock a copy of the live world and fit its ring, beside the running simulation (never pausing or touching it; one at a time; progress as knock_progress events, the end as knock_ended): the copy's drive stopped, knocked, followed for `horizon`, the bottom plate's normal force fitted with damped sinusoids. Every field has a default (plate-vz, 0.01, 30)",
        Some(json_body(json!({"type": "object", "additionalProperties": false, "properties": {
            "form": {"type": "string", "enum": ["plate-vz", "plate-vx", "pressure-step", "pressure-pulse"], "description": "a velocity impulse on the top plate (z or x) or a pressure step or pulse (0.05 time units)"},
            "size": {"type": "number", "minimum": -1, "maximum": 1, "description": "d/time for plate-vz and plate-vx (|size| ≤ 1), relative to p₀ for the pressure forms (|size| ≤ 0.5); non-zero"},
            "horizon": {"type": "number", "minimum": 20, "maximum": 60, "description": "time units the knocked copy is followed (the fit needs about ten periods of the ring)"}}}), false)),
        knock_status,
    );
    if let Some(r) = start_knock["responses"].as_object_mut() {
        if let Some(ok) = r.remove("200") {
            r.insert("202".into(), ok);
        }
    }
    start_knock["responses"]["409"] = conflict("a knock is already ringing");
    let get_knock = op(
        "The knock ringing, or the last one (null when none has run)",
        None,
        knock_status,
    );
    let mut cancel_knock = op("Cancel the ringing knock", None, knock_status);
    cancel_knock["responses"]["409"] = conflict("no knock is ringing");
    paths.insert(
        "/api/knock".into(),
        json!({"post": start_knock, "get": get_knock, "delete": cancel_knock}),
    );
    let mode_status = "the mode's status (ModeStatus: id, running, cancelling, phase {name: finding_stick | network | solving (with dofs) | projecting}, elapsed_s, started_at, current_run, request, result — which, t, copied_at, mode {index, omega, participation_ratio, z_polarisation, plate_participation, gamma, zeta, excitation}, q, omega_af, dofs_solved, zero_modes, unstable_modes, solve_s, positions and shape (x y z per grain), plate_shape, plate_position — once done —, ended)";
    let mut start_mode = op(
        "Compute the normal modes of a copy of the live world (its first stick state) beside the running simulation, and keep one mode's shape on the grains to animate (one at a time; the eigensolver within 2 GiB and one core; phases as mode_progress events, the end as mode_ended). The default, excited: the mode a knock of the top plate (v_z += 0.01) excites most; plate: the mode in which the top plate moves most",
        Some(json_body(json!({"type": "object", "additionalProperties": false, "properties": {
            "which": {"type": "string", "enum": ["excited", "plate"], "description": "the mode a knock excites most (default), or the one with the largest plate share"}}}), false)),
        mode_status,
    );
    if let Some(r) = start_mode["responses"].as_object_mut() {
        if let Some(ok) = r.remove("200") {
            r.insert("202".into(), ok);
        }
    }
    start_mode["responses"]["409"] = conflict(
        "the mode is already being computed (or a cancelled eigensolve is still finishing)",
    );
    let get_mode = op(
        "The mode being computed, or the last one (null when none has been)",
        None,
        mode_status,
    );
    let mut cancel_mode = op(
        "Cancel the mode's computation (it takes effect when the eigensolve returns)",
        None,
        mode_status,
    );
    cancel_mode["responses"]["409"] = conflict("no mode is being computed");
    paths.insert(
        "/api/mode".into(),
        json!({"post": start_mode, "get": get_mode, "delete": cancel_mode}),
    );
    let twins_status = "the twins' status (TwinsStatus: id, running, followed, horizon, started_at, request, omega, series [{name, t, x, mu, failed_at}] of the shaken copy, the one left alone and the null twins, result — shaken, left_alone, nulls (each copy's failure), advance, null_spread, beyond_null, text — once done —, current_run, ended)";
    let mut start_twins = op(
        "Fork the live world into twin faults beside the running simulation (one run at a time; progress as twins_progress events, the end as twins_ended): a copy shaken by the pressure perturbation at omega and amplitude (sustained, or a transient train of `periods`), a copy left alone and `null_twins` null twins (one grain 10⁻⁹ d/time faster: the chaos floor), followed side by side to their next failure (at most `horizon` time units each). Every field has a default",
        Some(json_body(json!({"type": "object", "additionalProperties": false, "properties": {
            "omega": {"type": "number", "nullable": true, "minimum": 0, "exclusiveMinimum": true, "maximum": 100, "description": "rad/time; default: the live perturbation's ω, else the lab's ω_ring, else Eq. (1)'s ω_AF"},
            "amplitude": {"type": "number", "minimum": 0, "exclusiveMinimum": true, "maximum": 0.2},
            "form": {"type": "string", "enum": ["compressive", "sin"]},
            "shape": {"type": "string", "enum": ["sustained", "transient"]},
            "periods": {"type": "number", "minimum": 1, "maximum": 1000},
            "null_twins": {"type": "integer", "minimum": 0, "maximum": 4},
            "horizon": {"type": "number", "minimum": 10, "maximum": 3000, "description": "time units each copy is followed at most"}}}), false)),
        twins_status,
    );
    if let Some(r) = start_twins["responses"].as_object_mut() {
        if let Some(ok) = r.remove("200") {
            r.insert("202".into(), ok);
        }
    }
    start_twins["responses"]["409"] = conflict(
        "twin faults are already running, or a slip is under way (the twins fork a stuck fault)",
    );
    let get_twins = op(
        "The twin faults running, or the last ones (null when none has run)",
        None,
        twins_status,
    );
    let mut cancel_twins = op("Cancel the running twin faults", None, twins_status);
    cancel_twins["responses"]["409"] = conflict("no twin faults are running");
    paths.insert(
        "/api/twins".into(),
        json!({"post": start_twins, "get": get_twins, "delete": cancel_twins}),
    );
    let mut song = op(
        "The live spectrogram of the fault's seismogram (the bottom plate's normal force): the windows of the last 50 time units centred after `since` (window 10, hop 1, detrended, Hann; power per bin in load²), each with its song share and amplitude around the ω_ring in use (the latest knock's, else the preset's; null before either)",
        None,
        "SongView: window, hop, d_omega, span, omega_ring, omega_ring_source, windows [{t, power, share, amplitude, omega_ring}]",
    );
    song["parameters"] = json!([{"name": "since", "in": "query", "schema": {"type": "number"}, "description": "time units; default: all windows kept"}]);
    paths.insert("/api/song".into(), json!({"get": song}));
    paths.insert(
        "/api/recording/resume".into(),
        json!({
            "post": {
                "summary": "Continue a recording (.rrd): its latest intact checkpoint at or before `at` (default the latest) becomes the state, paused. Decoded as it arrives; one upload at a time, at most 2 GiB",
                "parameters": [{"name": "at", "in": "query", "schema": {"type": "number", "minimum": -1e12, "maximum": 1e12}}],
                "requestBody": {"required": true, "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}},
                "responses": {
                    "200": {"description": state},
                    "400": {"description": "not a recording, a query parameter that is not `at` or not a number in range, or a checkpoint that does not restore", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}},
                    "409": conflict("another upload is being read"),
                    "413": {"description": "larger than 2 GiB"},
                    "422": {"description": "a recording without an intact checkpoint at or before `at`", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
                }
            }
        }),
    );
    paths.insert(
        "/api/spectrum".into(),
        json!({"post": {
            "summary": "Start a replica spectrum at the current time (runs beside the simulation; result over the WebSocket and at /api/spectrum/latest). Budgets: omega_max / bin_width ≤ 100 000 bins, (window / sample_dt + 1) × pad ≤ 4 194 304 transform points",
            "requestBody": json_body(json!({"type": "object", "additionalProperties": false, "properties": {
                "window": {"type": "number", "minimum": 0, "exclusiveMinimum": true, "maximum": 10000},
                "bin_width": {"type": "number", "minimum": 0, "exclusiveMinimum": true},
                "sample_dt": {"type": "number", "minimum": 0, "exclusiveMinimum": true},
                "omega_max": {"type": "number", "minimum": 0, "exclusiveMinimum": true, "maximum": 1000},
                "pad": {"type": "integer", "minimum": 1, "maximum": 256},
                "taper": {"type": "string", "enum": ["hann", "none"]}}}), false),
            "responses": {"202": {"description": "accepted: {id, t}"}, "400": {"description": "bad options"}, "409": conflict("two spectra already running"), "415": {"description": "the body is not sent as application/json"}}
        },
        "delete": {
            "summary": "Cancel the spectra in progress",
            "responses": {"200": {"description": state}, "409": conflict("no spectrum is running")}
        }}),
    );
    paths.insert(
        "/api/spectra/auto".into(),
        json!({"post": op(
            "Spectra along the run: a replica every `every` time units beside the running simulation (skipped, not queued, while the previous one runs), or null for off",
            Some(json_body(json!({"type": "object", "required": ["every"], "additionalProperties": false, "properties": {"every": {"type": "number", "nullable": true, "minimum": 1, "maximum": 1000}}}), true)),
            state)}),
    );
    paths.insert(
        "/api/spectra/along".into(),
        json!({"get": {"summary": "The finished spectra along the run: Ĉ(t, ω_j) at j = 20, 28, 36, at each replica's ω_AF and at the modal ω* (the paper's Fig. 1)", "responses": {"200": {"description": "{bin_width, bins, modal_bin, skipped, points: [{t, omega_star, omega_af, c_hat: [5]}]}"}}}}),
    );
    paths.insert(
        "/api/spectrum/latest".into(),
        json!({"get": {"summary": "The latest spectrum (omega, c_hat, omega_star, omega_af, bin_sum, correlation)", "responses": {"200": {"description": "spectrum"}, "404": {"description": "none yet"}}}}),
    );
    paths.insert(
        "/api/history".into(),
        json!({"get": {"summary": "Plate samples (every 0.1 time units) from index `since`", "parameters": [
            {"name": "since", "in": "query", "schema": {"type": "integer", "minimum": 0, "maximum": 2000000}},
            {"name": "max", "in": "query", "schema": {"type": "integer", "minimum": 0, "maximum": 20000}}],
            "responses": {"200": {"description": "{from, samples, sigma}: sigma holds σ(t) of the backbone as [t, σ] at the frames published within the samples' span (the latest 20 000 frames of the run)"}, "400": {"description": "a query parameter that is not `since` or `max`, or not a number in range", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}}}}),
    );
    paths.insert(
        "/api/speed".into(),
        json!({"post": op("Limit the simulation speed (time units per wall second) or null for as fast as possible",
            Some(json_body(json!({"type": "object", "required": ["real_time_factor"], "properties": {"real_time_factor": {"type": "number", "nullable": true, "minimum": 0.01, "maximum": 10000}}}), true)), state)}),
    );
    paths.insert(
        "/api/recording".into(),
        json!({"get": {"summary": "The current Rerun recording (.rrd), flushed", "responses": {"200": {"description": "rrd file", "content": {"application/octet-stream": {}}}, "404": {"description": "not recording"}}}}),
    );
    paths.insert(
        "/api/geometry".into(),
        json!({"get": {"summary": "Fixed geometry for drawing: lx, ly, grain radii, bottom spheres, top-plate sphere offsets, back faces", "responses": {"200": {"description": "geometry"}}}}),
    );
    paths.insert(
        "/api/clock".into(),
        json!({"get": {"summary": "The lab's clock: the simulation time of the latest frame the worker published (what a page compares with the frame it shows to say how far behind it is), its step and frame number, running or paused; answered without waiting for the worker", "responses": {"200": {"description": "clock"}}}}),
    );
    paths.insert(
        "/api/presets".into(),
        json!({"get": {"summary": "The shipped presets: [{name, summary, slips_per_1000, failures_per_1000}] (slips_per_1000: the model's slip rate of either class in the oscillations study, failures_per_1000: its failures' rate from the shipped state, docs/model.md; each or null; POST /api/reset {\"preset\": name} starts from one)", "responses": {"200": {"description": "presets"}}}}),
    );
    paths.insert("/api/openapi.json".into(), json!({"get": {"summary": "This document", "responses": {"200": {"description": "OpenAPI 3 document", "content": {"application/json": {"schema": {"type": "object", "required": ["openapi", "paths", "components"]}}}}}}}));
    paths.insert(
        "/api/ws".into(),
        json!({"get": {
            "summary": "WebSocket: binary frames (FLF1: JSON header + Float32 positions, speeds, u8 classes), JSON events and replies out, JSON commands in",
            "description": "The messages' schemas are components: `x-messages` names them. A binary message is `FLF1`, a u32 (little-endian) header length H, H bytes of JSON (WsFrameHeader), zero bytes to a multiple of 4, then 3n Float32 positions [d], n Float32 speeds [d/time] and n u8 classes (0 backbone, 1 rattler), n the header's grain count. At most 64 sessions (more: 503); a client message over 64 KiB closes its session with 1009.",
            "x-messages": {
                "server_binary_header": schemas::r("WsFrameHeader"),
                "server_text": schemas::r("WsServerText"),
                "client_text": schemas::r("WsCommand")
            },
            "responses": {"101": {"description": "switching protocols"}}}}),
    );
    paths.insert("/".into(), json!({"get": {"summary": "The browser UI", "responses": {"200": {"description": "HTML", "content": {"text/html": {}}}}}}));
    let not_in_guide = json!({"description": "no such file in the guide", "content": {"application/json": {"schema": schemas::r("Error")}}});
    paths.insert("/guide".into(), json!({"get": {"summary": "The teacher's guide: to /guide/", "responses": {"308": {"description": "to /guide/"}, "200": {"description": "the guide, where a client follows the redirect", "content": {"text/html": {}}}}}}));
    paths.insert("/guide/".into(), json!({"get": {"summary": "The teacher's guide (docs/teaching.md of the source tree, rendered)", "responses": {"200": {"description": "HTML", "content": {"text/html": {}}}, "404": not_in_guide.clone()}}}));
    let mut guide_types = serde_json::Map::new();
    for (_, t) in super::guide::CONTENT_TYPES {
        guide_types.insert(t.split(';').next().unwrap_or(t).into(), json!({}));
    }
    paths.insert("/guide/{path}".into(), json!({"get": {
        "summary": "A file of the guide's folder (docs/ of the source tree): Markdown rendered as HTML, pictures and tables as they are; plain names only, at most 8 MiB",
        "parameters": [{"name": "path", "in": "path", "required": true, "schema": {"type": "string", "maxLength": 200}}],
        "responses": {"200": {"description": "the file", "content": guide_types}, "404": not_in_guide}}}));
    name_operations(&mut paths);
    type_responses(&mut paths);
    link_operations(&mut paths);
    json!({
        "openapi": "3.0.3",
        "info": {"title": "fault-lab", "version": env!("CARGO_PKG_VERSION"),
                 "description": "Granular fault lab. Units: m, d, sqrt(m/k_m). Every request may also be answered 421 (a Host the lab does not answer to), 401 (off loopback: no or a wrong token, sent as `Authorization: Bearer`), 403 (a state-changing request or WebSocket upgrade from another Origin), 405 (a method the path does not have), 408 (over 30 s), 413 (a body over 64 KiB, or the uploads' own limits), 503 (more than 64 requests in flight); every error of /api/ is a JSON {\"error\": …}."},
        "paths": paths,
        "components": {"schemas": schemas::components()}
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_link_joins_two_documented_operations() {
        let doc = document();
        let ids: Vec<String> = ROUTES.iter().map(|(m, p)| operation_id(m, p)).collect();
        let unique: std::collections::BTreeSet<&String> = ids.iter().collect();
        assert_eq!(unique.len(), ids.len(), "operation ids collide: {ids:?}");
        let mut n = 0;
        for l in links() {
            let (method, path, status, name) = (l.method, l.path, l.status, l.name);
            let link = &doc["paths"][path][method]["responses"][status]["links"][name];
            assert!(link.is_object(), "{method} {path} {status}: no link {name}");
            let to = operation_id(l.to_method, l.to_path);
            assert_eq!(link["operationId"], json!(to));
            assert_eq!(
                doc["paths"][l.to_path][l.to_method]["operationId"],
                json!(to),
                "the link {name} points at no operation"
            );
            n += 1;
        }
        assert_eq!(n, 24);
        let next = &doc["paths"]["/api/history"]["get"]["responses"]["200"]["links"]["Next"];
        assert_eq!(next["parameters"]["since"], "$response.body#/from");
    }

    #[test]
    fn every_link_expression_reads_a_json_response() {
        // a runner evaluates `$response.body…` by parsing the response as JSON: a link that
        // reads a binary body (the snapshot) errors in schemathesis' default runner
        let doc = document();
        let snapshot = &doc["paths"]["/api/snapshot"]["get"]["responses"]["200"]["content"];
        assert!(
            snapshot.get("application/octet-stream").is_some(),
            "the rule below would not see the snapshot's body"
        );
        let mut read = 0;
        for l in links() {
            let Some((_, expr)) = l.sets else { continue };
            if !expr.starts_with("$response.body") {
                continue;
            }
            read += 1;
            let content = &doc["paths"][l.path][l.method]["responses"][l.status]["content"];
            let types: Vec<&String> = content
                .as_object()
                .map(|c| c.keys().collect())
                .unwrap_or_default();
            // an operation without a declared body answers JSON (`op`); a declared one must be
            assert!(
                types.iter().all(|t| t.as_str() == "application/json"),
                "{} {} {}: link {} reads a body of {types:?}",
                l.method,
                l.path,
                l.status,
                l.name
            );
        }
        assert!(read >= 1, "no link reads a response body");
    }
}
