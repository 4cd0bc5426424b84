//! A check of a JSON value against a schema of the lab's OpenAPI 3.0 document, by the
//! `jsonschema` crate (JSON Schema 2020-12). The document's schemas are first translated from
//! OpenAPI 3.0's dialect: `nullable: true` becomes "null, or the schema", 3.0's boolean
//! `exclusiveMinimum` the 2020-12 bound, and `#/components/schemas/NAME` references point
//! into `$defs`. A keyword the translation does not know fails the check, so a schema cannot
//! pass by using one it would leave out.

use serde_json::{json, Map, Value};

/// The keywords of the document's subset; any other fails the translation.
const KNOWN: [&str; 19] = [
    "$ref",
    "allOf",
    "oneOf",
    "anyOf",
    "nullable",
    "type",
    "enum",
    "required",
    "properties",
    "additionalProperties",
    "items",
    "minItems",
    "maxItems",
    "minimum",
    "maximum",
    "exclusiveMinimum",
    "description",
    "format",
    "title",
];

/// `Ok` if `v` matches `schema` (its references resolved in `doc`); else where and why not.
pub fn check(doc: &Value, schema: &Value, v: &Value) -> Result<(), String> {
    let mut defs = Map::new();
    if let Some(components) = doc["components"]["schemas"].as_object() {
        for (name, s) in components {
            defs.insert(name.clone(), translate(s, name)?);
        }
    }
    let root = json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$defs": defs,
        "allOf": [translate(schema, "$")?],
    });
    let validator = jsonschema::draft202012::new(&root)
        .map_err(|e| format!("the schema does not compile: {e}"))?;
    let errors: Vec<String> = validator
        .iter_errors(v)
        .map(|e| format!("{}: {e}", e.instance_path()))
        .collect();
    if errors.is_empty() {
        Ok(())
    } else {
        Err(errors.join("; "))
    }
}

/// `check` against the component `name`.
pub fn check_component(doc: &Value, name: &str, v: &Value) -> Result<(), String> {
    if doc["components"]["schemas"][name].is_null() {
        return Err(format!("no component {name}"));
    }
    check(
        doc,
        &json!({"$ref": format!("#/components/schemas/{name}")}),
        v,
    )
}

/// One OpenAPI 3.0 schema as JSON Schema 2020-12 (`at` names it in errors).
fn translate(s: &Value, at: &str) -> Result<Value, String> {
    let Some(o) = s.as_object() else {
        return Err(format!("{at}: the schema is not an object: {s}"));
    };
    if let Some(k) = o.keys().find(|k| !KNOWN.contains(&k.as_str())) {
        return Err(format!("{at}: unsupported keyword {k}"));
    }
    let exclusive = o.get("exclusiveMinimum") == Some(&Value::Bool(true));
    let mut out = Map::new();
    for (k, v) in o {
        let inner = format!("{at}.{k}");
        let value = match k.as_str() {
            "nullable" | "exclusiveMinimum" => continue,
            "$ref" => {
                let r = v.as_str().unwrap_or_default();
                let name = r
                    .strip_prefix("#/components/schemas/")
                    .ok_or_else(|| format!("{at}: unsupported $ref {r}"))?;
                json!(format!("#/$defs/{name}"))
            }
            "minimum" if exclusive => {
                out.insert("exclusiveMinimum".into(), v.clone());
                continue;
            }
            "properties" => {
                let mut props = Map::new();
                for (name, sub) in v.as_object().into_iter().flatten() {
                    props.insert(name.clone(), translate(sub, &format!("{inner}.{name}"))?);
                }
                Value::Object(props)
            }
            "items" => translate(v, &inner)?,
            "allOf" | "oneOf" | "anyOf" => Value::Array(
                v.as_array()
                    .into_iter()
                    .flatten()
                    .enumerate()
                    .map(|(i, sub)| translate(sub, &format!("{inner}[{i}]")))
                    .collect::<Result<_, _>>()?,
            ),
            "additionalProperties" if !v.is_boolean() => {
                return Err(format!("{at}: additionalProperties schemas unsupported"));
            }
            _ => v.clone(),
        };
        out.insert(k.clone(), value);
    }
    let schema = Value::Object(out);
    Ok(if o.get("nullable") == Some(&Value::Bool(true)) {
        json!({"anyOf": [{"type": "null"}, schema]})
    } else {
        schema
    })
}
