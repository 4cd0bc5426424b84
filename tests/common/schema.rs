//! A check of a JSON value against a schema of the lab's OpenAPI 3.1 document, by the
//! `jsonschema` crate. OpenAPI 3.1's schemas are JSON Schema 2020-12, so the document's
//! components are checked as they are: the schema to check against sits in a root that holds
//! the document's `components`, where its `#/components/schemas/NAME` references point.

use serde_json::{json, Value};

/// `Ok` if `v` matches `schema` (its references resolved in `doc`); else where and why not.
pub fn check(doc: &Value, schema: &Value, v: &Value) -> Result<(), String> {
    let root = json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "components": doc["components"],
        "allOf": [schema],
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
