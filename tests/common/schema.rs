//! A check of a JSON value against a schema of the lab's OpenAPI 3.0 document: the subset
//! the document uses (`$ref` to its components, `allOf`, `oneOf`, `anyOf`, `nullable`,
//! `type`, `enum`, `required`, `properties`, `additionalProperties: false`, `items`,
//! `minItems`/`maxItems`, `minimum`/`maximum` with 3.0's boolean `exclusiveMinimum`). A
//! keyword it does not know fails the check, so a schema cannot pass by using one.

use serde_json::Value;

/// Keywords that say nothing about a value.
const ANNOTATIONS: [&str; 3] = ["description", "format", "title"];

/// `Ok` if `v` matches `schema` (resolved in `doc`); else where and why not.
pub fn check(doc: &Value, schema: &Value, v: &Value) -> Result<(), String> {
    at(doc, schema, v, "$")
}

/// `check` against the component `name`.
pub fn check_component(doc: &Value, name: &str, v: &Value) -> Result<(), String> {
    check_component_at(doc, name, v, "$")
}

fn at(doc: &Value, s: &Value, v: &Value, path: &str) -> Result<(), String> {
    let Some(obj) = s.as_object() else {
        return Err(format!("{path}: the schema is not an object: {s}"));
    };
    if let Some(r) = obj.get("$ref").and_then(Value::as_str) {
        let name = r
            .strip_prefix("#/components/schemas/")
            .ok_or_else(|| format!("{path}: unsupported $ref {r}"))?;
        return check_component_at(doc, name, v, path);
    }
    if v.is_null() && obj.get("nullable") == Some(&Value::Bool(true)) {
        return Ok(());
    }
    for (k, want) in obj {
        match k.as_str() {
            "nullable" | "required" | "minItems" | "maxItems" | "exclusiveMinimum" => {}
            k if ANNOTATIONS.contains(&k) => {}
            "type" => {
                let t = want.as_str().unwrap_or("");
                let ok = match t {
                    "object" => v.is_object(),
                    "array" => v.is_array(),
                    "string" => v.is_string(),
                    "boolean" => v.is_boolean(),
                    "number" => v.is_number(),
                    "integer" => v.is_i64() || v.is_u64(),
                    _ => return Err(format!("{path}: unknown type {t}")),
                };
                if !ok {
                    return Err(format!("{path}: {v} is not of type {t}"));
                }
            }
            "enum" => {
                let options = want.as_array().cloned().unwrap_or_default();
                if !options.contains(v) {
                    return Err(format!("{path}: {v} is none of {want}"));
                }
            }
            "allOf" => {
                for (i, sub) in want.as_array().into_iter().flatten().enumerate() {
                    at(doc, sub, v, &format!("{path}(allOf {i})"))?;
                }
            }
            "anyOf" | "oneOf" => {
                let subs = want.as_array().cloned().unwrap_or_default();
                let errors: Vec<String> = subs
                    .iter()
                    .filter_map(|sub| at(doc, sub, v, path).err())
                    .collect();
                let matched = subs.len() - errors.len();
                if matched == 0 {
                    return Err(format!(
                        "{path}: matches none of the {k} ({})",
                        errors.join("; ")
                    ));
                }
                if k == "oneOf" && matched > 1 {
                    return Err(format!("{path}: matches {matched} of the oneOf"));
                }
            }
            "properties" => {
                let Some(fields) = v.as_object() else {
                    continue;
                };
                let props = want.as_object().cloned().unwrap_or_default();
                for (name, sub) in &props {
                    if let Some(x) = fields.get(name) {
                        at(doc, sub, x, &format!("{path}.{name}"))?;
                    }
                }
                if obj.get("additionalProperties") == Some(&Value::Bool(false)) {
                    if let Some(extra) = fields.keys().find(|f| !props.contains_key(*f)) {
                        return Err(format!("{path}: field {extra} not allowed"));
                    }
                }
            }
            "additionalProperties" => {
                if !want.is_boolean() {
                    return Err(format!("{path}: additionalProperties schemas unsupported"));
                }
            }
            "items" => {
                for (i, x) in v.as_array().into_iter().flatten().enumerate() {
                    at(doc, want, x, &format!("{path}[{i}]"))?;
                }
            }
            "minimum" | "maximum" => {
                let (Some(x), Some(bound)) = (v.as_f64(), want.as_f64()) else {
                    continue;
                };
                let exclusive = k == "minimum" && obj.get("exclusiveMinimum") == Some(&true.into());
                let ok = match (k.as_str(), exclusive) {
                    ("minimum", true) => x > bound,
                    ("minimum", false) => x >= bound,
                    _ => x <= bound,
                };
                if !ok {
                    return Err(format!("{path}: {x} outside the {k} {bound}"));
                }
            }
            other => return Err(format!("{path}: unsupported keyword {other}")),
        }
    }
    if let Some(fields) = v.as_object() {
        for name in obj
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let name = name.as_str().unwrap_or("");
            if !fields.contains_key(name) {
                return Err(format!("{path}: required field {name} missing"));
            }
        }
    }
    if let Some(items) = v.as_array() {
        let n = items.len() as u64;
        if obj
            .get("minItems")
            .and_then(Value::as_u64)
            .is_some_and(|m| n < m)
            || obj
                .get("maxItems")
                .and_then(Value::as_u64)
                .is_some_and(|m| n > m)
        {
            return Err(format!("{path}: {n} items, outside the schema's count"));
        }
    }
    Ok(())
}

fn check_component_at(doc: &Value, name: &str, v: &Value, path: &str) -> Result<(), String> {
    let schema = &doc["components"]["schemas"][name];
    if schema.is_null() {
        return Err(format!("{path}: no component {name}"));
    }
    at(doc, schema, v, &format!("{path}<{name}>"))
}
