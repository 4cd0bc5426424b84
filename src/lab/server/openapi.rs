//! The OpenAPI 3.1 document of the REST API, served at `/api/openapi.json`. Its schemas are
//! derived from the request and response types themselves (`utoipa::ToSchema` on each, the
//! field's documentation its description; [`Schemas`] names the roots, utoipa collects what
//! they contain), and its operations from their handlers (`#[utoipa::path]` in `mod.rs`,
//! `ws.rs`, `guide.rs`: summary, body, statuses and the component of each answer), which the
//! router is built from (`api_routes`), so neither a type nor a route can change without its
//! description. This file adds what neither carries: the operation ids, the links a stateful
//! client follows, which request bodies may be left out, the WebSocket's messages
//! (`x-messages`), the page, and two constraints the derive cannot state (a WebSocket
//! command's unknown fields, a scan's forms each once).

use crate::lab::api::{
    Clock, ErrorBody, Frame, Geometry, History, PerturbRequest, PresetInfo, ResetRequest,
    SpectrumStarted, StateInfo,
};
use crate::lab::jobs::knock::{KnockRequest, KnockStatus};
use crate::lab::jobs::mode::{ModeRequest, ModeStatus};
use crate::lab::jobs::scan::{ScanRequest, ScanStatus};
use crate::lab::jobs::twins::{TwinsRequest, TwinsStatus};
use crate::lab::song::SongView;
use crate::measure::spectrum::{Spectrum, SpectrumOptions};
use serde_json::{json, Value};
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;

/// The roots of the document's components: every request body, every answer, the
/// WebSocket's messages. The types they contain are collected with them.
#[derive(OpenApi)]
#[openapi(components(schemas(
    ErrorBody,
    StateInfo,
    Spectrum,
    SpectrumStarted,
    crate::lab::api::AlongSeries,
    History,
    Geometry,
    Clock,
    PresetInfo,
    ScanStatus,
    KnockStatus,
    ModeStatus,
    TwinsStatus,
    SongView,
    Frame,
    super::protocol::WsServerText,
    super::protocol::WsCommand,
    PerturbRequest,
    ResetRequest,
    ScanRequest,
    KnockRequest,
    ModeRequest,
    TwinsRequest,
    SpectrumOptions,
    super::AutoRequest,
    super::SpeedRequest,
)))]
struct Schemas;

/// The components, by name, as utoipa derives them.
pub(crate) fn components() -> serde_json::Map<String, Value> {
    let derived = serde_json::to_value(Schemas::openapi().components).unwrap_or_default();
    let mut schemas = derived["schemas"].as_object().cloned().unwrap_or_default();
    // serde's `deny_unknown_fields` on the tagged enum of commands holds for each variant (the
    // server refuses `{"cmd": "start", "x": 1}`); the derive carries it to structs only
    if let Some(variants) = schemas
        .get_mut("WsCommand")
        .and_then(|c| c.get_mut("oneOf"))
        .and_then(Value::as_array_mut)
    {
        for v in variants {
            v["additionalProperties"] = json!(false);
        }
    }
    // a scan's forms are each named once (the request's check refuses a repeat); the derive
    // has no `uniqueItems`
    // (and so are they in the scan status's echo of the request)
    for request in ["ScanRequest", "ScanRequestEcho"] {
        if let Some(forms) = schemas
            .get_mut(request)
            .and_then(|r| r.pointer_mut("/properties/forms"))
        {
            forms["uniqueItems"] = json!(true);
        }
    }
    schemas
}

/// The component `name`.
pub(crate) fn r(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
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

/// Request bodies that may be left out: every field has a default (no body is `{}`).
const OPTIONAL_BODIES: [(&str, &str); 6] = [
    ("post", "/api/reset"),
    ("post", "/api/scan"),
    ("post", "/api/knock"),
    ("post", "/api/mode"),
    ("post", "/api/twins"),
    ("post", "/api/spectrum"),
];

/// Every (method, path) of the document: what the router routes.
pub fn routes() -> Vec<(String, String)> {
    let doc = document();
    let mut all = Vec::new();
    for (path, ops) in doc["paths"].as_object().into_iter().flatten() {
        for method in ops.as_object().into_iter().flatten().map(|o| o.0) {
            all.push((method.clone(), path.clone()));
        }
    }
    all
}

/// The document.
pub fn document() -> Value {
    let mut routed = OpenApiRouter::<super::AppState>::new()
        .nest("/api", super::api_routes())
        .merge(super::guide_routes());
    let derived = serde_json::to_value(routed.to_openapi()).unwrap_or_default();
    let mut paths = derived["paths"].as_object().cloned().unwrap_or_default();
    // the page is the static folder's, served where no route is
    paths.insert("/".into(), json!({"get": {"summary": "The browser UI", "responses": {"200": {"description": "HTML", "content": {"text/html": {}}}}}}));
    if let Some(ws) = paths.get_mut("/api/ws").and_then(|p| p.get_mut("get")) {
        ws["x-messages"] = json!({
            "server_binary_header": r("WsFrameHeader"),
            "server_text": r("WsServerText"),
            "client_text": r("WsCommand")
        });
    }
    // a guide file is one of the guide's types
    if let Some(ok) = paths
        .get_mut("/guide/{path}")
        .and_then(|p| p.pointer_mut("/get/responses/200"))
    {
        let mut types = serde_json::Map::new();
        for (_, t) in super::guide::CONTENT_TYPES {
            types.insert(t.split(';').next().unwrap_or(t).into(), json!({}));
        }
        ok["content"] = Value::Object(types);
    }
    for (method, path) in OPTIONAL_BODIES {
        if let Some(body) = paths
            .get_mut(path)
            .and_then(|p| p.get_mut(method))
            .and_then(|o| o.get_mut("requestBody"))
        {
            body["required"] = json!(false);
        }
    }
    name_operations(&mut paths);
    link_operations(&mut paths);
    let mut schemas = components();
    if let Some(more) = derived["components"]["schemas"].as_object() {
        for (name, s) in more {
            schemas.entry(name.clone()).or_insert_with(|| s.clone());
        }
    }
    json!({
        "openapi": "3.1.0",
        "info": {"title": "fault-lab", "version": env!("CARGO_PKG_VERSION"),
                 "description": "Granular fault lab. Units: m, d, sqrt(m/k_m). Every request may also be answered 421 (a Host the lab does not answer to), 401 (off loopback: no or a wrong token, sent as `Authorization: Bearer`), 403 (a state-changing request or WebSocket upgrade from another Origin), 405 (a method the path does not have), 408 (over 30 s), 413 (a body over 64 KiB, or the uploads' own limits), 503 (more than 64 requests in flight); every error of /api/ is a JSON {\"error\": …}."},
        "paths": paths,
        "components": {"schemas": schemas}
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every schema object (one with `properties`) inside `v`, with where it is.
    fn objects<'a>(v: &'a Value, at: String, out: &mut Vec<(String, &'a Value)>) {
        match v {
            Value::Object(o) => {
                if o.contains_key("properties") {
                    out.push((at.clone(), v));
                }
                for (k, sub) in o {
                    objects(sub, format!("{at}.{k}"), out);
                }
            }
            Value::Array(a) => {
                for (i, sub) in a.iter().enumerate() {
                    objects(sub, format!("{at}[{i}]"), out);
                }
            }
            _ => {}
        }
    }

    /// Every field of an answer is listed as required: serde writes every one (`null` for an
    /// absent option), so a field the document calls optional is one its type forgot to say
    /// `required = true` of. What may be absent: the fields of request bodies (each has a
    /// default) — the statuses echo a request as its `…Echo`, every field required — and
    /// the reply's fields that only some commands answer.
    #[test]
    fn every_field_of_an_answer_is_required() {
        let requests = [
            "PerturbRequest",
            "ResetRequest",
            "ScanRequest",
            "KnockRequest",
            "ModeRequest",
            "TwinsRequest",
            "SpectrumOptions",
            "WsCommand",
        ];
        let c = components();
        let mut fields = 0;
        for (name, schema) in &c {
            if requests.contains(&name.as_str()) {
                continue;
            }
            let mut found = Vec::new();
            objects(schema, name.clone(), &mut found);
            for (at, o) in found {
                let required: Vec<&str> = o["required"]
                    .as_array()
                    .map(|r| r.iter().filter_map(Value::as_str).collect())
                    .unwrap_or_default();
                for field in o["properties"]
                    .as_object()
                    .into_iter()
                    .flatten()
                    .map(|p| p.0)
                {
                    if name == "WsReply" && !["reply_to", "ok"].contains(&field.as_str()) {
                        continue;
                    }
                    assert!(
                        required.contains(&field.as_str()),
                        "{at}: {field} is not required"
                    );
                    fields += 1;
                }
            }
        }
        // the answers hold a few hundred fields: a walk that found none would pass anything
        assert!(fields > 300, "only {fields} fields found");
        // each echo is there, referenced by its status, with its request's fields
        for (status, request) in [
            ("ScanStatus", "ScanRequest"),
            ("KnockStatus", "KnockRequest"),
            ("ModeStatus", "ModeRequest"),
            ("TwinsStatus", "TwinsRequest"),
        ] {
            let echo = format!("{request}Echo");
            assert_eq!(
                c[status]["properties"]["request"]["$ref"],
                json!(format!("#/components/schemas/{echo}")),
                "{status}"
            );
            let keys = |name: &str| -> Vec<String> {
                c[name]["properties"]
                    .as_object()
                    .map(|p| p.keys().cloned().collect())
                    .unwrap_or_default()
            };
            assert!(!keys(request).is_empty(), "{request}");
            assert_eq!(keys(&echo), keys(request), "{echo}");
            // the same constraints on each field, but for the defaults the echo leaves out
            let mut bare = c[request]["properties"].clone();
            for (_, p) in bare.as_object_mut().into_iter().flatten() {
                if let Some(p) = p.as_object_mut() {
                    p.remove("default");
                }
            }
            assert_eq!(c[&echo]["properties"], bare, "{echo}");
        }
    }

    /// Every `$ref` of the document names one of its components (a type renamed under a
    /// hand-written operation would leave one dangling).
    #[test]
    fn every_reference_names_a_component() {
        fn refs<'a>(v: &'a Value, out: &mut Vec<&'a str>) {
            match v {
                Value::Object(o) => {
                    if let Some(Value::String(r)) = o.get("$ref") {
                        out.push(r);
                    }
                    o.values().for_each(|s| refs(s, out));
                }
                Value::Array(a) => a.iter().for_each(|s| refs(s, out)),
                _ => {}
            }
        }
        let doc = document();
        let mut all = Vec::new();
        refs(&doc, &mut all);
        for r in &all {
            let name = r.strip_prefix("#/components/schemas/");
            assert!(
                name.is_some_and(|n| doc["components"]["schemas"][n].is_object()),
                "{r} names no component"
            );
        }
        assert!(all.len() > 60, "only {} references", all.len());
    }

    /// `v` checked against the document's component `name` by the `jsonschema` crate.
    fn against(doc: &Value, name: &str, v: &Value) -> Result<(), String> {
        let root = json!({
            "components": doc["components"],
            "$ref": format!("#/components/schemas/{name}"),
        });
        let validator = jsonschema::draft202012::new(&root).expect("the schema compiles");
        validator.validate(v).map_err(|e| e.to_string())
    }

    /// A measured figure that is undefined goes out as `null` (JSON has no NaN) and its
    /// schema allows it; a clock or a count does not: the derived schemas of a few answers
    /// against the types' own serialisation, by the `jsonschema` crate.
    #[test]
    fn undefined_figures_are_nullable_and_plain_numbers_are_not() {
        let doc = document();
        let check = |name: &str, v: &Value| against(&doc, name, v);
        let nan = f64::NAN;
        let spectrum = crate::measure::spectrum::Spectrum {
            t: 3.0,
            omega: vec![0.0, 0.1],
            c_hat: vec![nan, 0.5],
            bin_sum: nan,
            omega_star: nan,
            peak: nan,
            omega_af: 2.0,
            correlation: vec![1.0, nan],
            sample_dt: 0.1,
            kinetic_energy: nan,
        };
        let v = serde_json::to_value(&spectrum).unwrap();
        assert!(v["bin_sum"].is_null(), "serde writes NaN as null");
        check("Spectrum", &v).unwrap();
        let mut clockless = v.clone();
        clockless["t"] = Value::Null;
        assert!(
            check("Spectrum", &clockless).is_err(),
            "t is a plain number"
        );
        let mut missing = v.clone();
        missing.as_object_mut().unwrap().remove("peak");
        assert!(check("Spectrum", &missing).is_err(), "peak is required");
        let classes = crate::measure::rattlers::ClassStats {
            rattler_fraction: nan,
            backbone_kinetic_energy: nan,
            rattler_kinetic_energy: nan,
        };
        check("ClassStats", &serde_json::to_value(classes).unwrap()).unwrap();
        let clock = crate::lab::api::Clock {
            t: 1.0,
            step: 2,
            seq: 3,
            running: true,
        };
        let mut v = serde_json::to_value(clock).unwrap();
        check("Clock", &v).unwrap();
        v["step"] = json!(-1);
        assert!(check("Clock", &v).is_err(), "a step is a count");
    }

    /// A row of N numbers (`api::Row`) is described as exactly N: a point of two or four
    /// numbers, or a [t, σ] of three, is refused; σ may be null (undefined), a plate
    /// sphere's coordinate not.
    #[test]
    fn rows_of_numbers_state_their_length() {
        let doc = document();
        let check = |name: &str, v: &Value| against(&doc, name, v);
        let w = crate::engine::io::shipped::default_world().expect("the shipped state");
        let geometry = serde_json::to_value(crate::lab::api::Geometry::of(&w)).unwrap();
        assert_eq!(geometry["bottom"][0].as_array().map(Vec::len), Some(3));
        check("Geometry", &geometry).unwrap();
        for (field, bad) in [
            ("bottom", json!([1.0, 2.0])),
            ("top_offsets", json!([1.0, 2.0, 3.0, 4.0])),
            ("bottom", json!([1.0, null, 3.0])),
        ] {
            let mut g = geometry.clone();
            g[field][0] = bad.clone();
            assert!(check("Geometry", &g).is_err(), "{field}: {bad}");
        }
        let history = crate::lab::api::History {
            from: 0,
            samples: vec![],
            sigma: vec![
                crate::lab::api::Row([1.0, f64::NAN]),
                crate::lab::api::Row([2.0, 3.5]),
            ],
        };
        let v = serde_json::to_value(&history).unwrap();
        assert_eq!(v["sigma"], json!([[1.0, null], [2.0, 3.5]]));
        check("History", &v).unwrap();
        let mut long = v.clone();
        long["sigma"][1] = json!([2.0, 3.5, 4.0]);
        assert!(check("History", &long).is_err(), "a [t, σ] of three");
        // a Row as a field of its own (not inside a Vec): the along-series point's five Ĉ
        let nan = f64::NAN;
        let point = crate::lab::api::AlongPoint {
            t: 1.0,
            omega_star: nan,
            omega_af: 2.0,
            c_hat: crate::lab::api::Row([0.1, nan, 0.3, 0.4, 0.5]),
        };
        let v = serde_json::to_value(point).unwrap();
        check("AlongPoint", &v).unwrap();
        let mut four = v.clone();
        four["c_hat"] = json!([0.1, 0.2, 0.3, 0.4]);
        assert!(check("AlongPoint", &four).is_err(), "four Ĉ");
    }

    /// `GET /api/openapi.json` answers a JSON object, and says so (not the empty schema that
    /// admits anything).
    #[test]
    fn the_document_describes_its_own_route_as_an_object() {
        let doc = document();
        let schema = doc
            .pointer(
                "/paths/~1api~1openapi.json/get/responses/200/content/application~1json/schema",
            )
            .cloned()
            .unwrap_or_else(|| panic!("no schema for /api/openapi.json"));
        assert_eq!(schema["type"], json!("object"), "{schema}");
        let validator = jsonschema::draft202012::new(&schema).expect("the schema compiles");
        assert!(validator.is_valid(&doc));
        assert!(!validator.is_valid(&json!([1, 2])));
    }

    #[test]
    fn every_link_joins_two_documented_operations() {
        let doc = document();
        let ids: Vec<String> = routes().iter().map(|(m, p)| operation_id(m, p)).collect();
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
