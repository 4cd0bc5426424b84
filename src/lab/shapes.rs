//! Shapes the API's schemas share, apart from the types that use them (so that the job kinds
//! and `api`, which names their statuses, both use them without naming each other): a row of
//! N numbers described as exactly N (`Row`), and a request as a status echoes it (`echoed!`).
//!
//! May use: serde, serde_json, utoipa. Names nothing else of the lab.

use serde::Serialize;

/// N numbers written as a JSON array of exactly N: a point x, y, z, or a pair such as
/// [t, σ]. The OpenAPI document takes its length from N (`minItems` = `maxItems` = N), so the
/// type and its description cannot disagree; with `UNDEFINED` an element may be `null` (serde
/// writes an undefined figure, NaN, as `null`), without it each is a plain number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<const N: usize, const UNDEFINED: bool = false>(pub [f64; N]);

impl<const N: usize, const UNDEFINED: bool> Serialize for Row<N, UNDEFINED> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.0.iter())
    }
}

impl<const N: usize, const UNDEFINED: bool> utoipa::PartialSchema for Row<N, UNDEFINED> {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{
            ArrayBuilder, KnownFormat, ObjectBuilder, SchemaFormat, SchemaType, Type,
        };
        let number = if UNDEFINED {
            SchemaType::Array(vec![Type::Number, Type::Null])
        } else {
            SchemaType::Type(Type::Number)
        };
        ArrayBuilder::new()
            .items(
                ObjectBuilder::new()
                    .schema_type(number)
                    .format(Some(SchemaFormat::KnownFormat(KnownFormat::Double))),
            )
            .min_items(Some(N))
            .max_items(Some(N))
            .into()
    }
}

impl<const N: usize, const UNDEFINED: bool> utoipa::ToSchema for Row<N, UNDEFINED> {
    /// `Row3`, `Row2OrNull`, …: one component name per shape, should a field refer to one
    /// rather than inline it.
    fn name() -> std::borrow::Cow<'static, str> {
        format!("Row{N}{}", if UNDEFINED { "OrNull" } else { "" }).into()
    }
}

/// The schema of a request as a job's status echoes it: the request's, with every property
/// required (serde writes each field, where the request itself may leave any out for its
/// default), the request's defaults left out and `description` in place of its own.
pub(crate) fn every_field_required(
    schema: utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>,
    description: &str,
) -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
    // as JSON, where a property's `default` sits the same way whatever its kind (a `$ref`
    // beside one, an array, a plain value)
    let Ok(mut v) = serde_json::to_value(&schema) else {
        return schema;
    };
    let Some(o) = v.as_object_mut() else {
        return schema;
    };
    let names: Vec<serde_json::Value> = o
        .get("properties")
        .and_then(|p| p.as_object())
        .map(|p| p.keys().cloned().map(serde_json::Value::String).collect())
        .unwrap_or_default();
    if names.is_empty() {
        return schema;
    }
    o.insert("required".into(), serde_json::Value::Array(names));
    o.insert("description".into(), description.into());
    o.remove("default");
    if let Some(props) = o.get_mut("properties").and_then(|p| p.as_object_mut()) {
        for p in props.values_mut().filter_map(|p| p.as_object_mut()) {
            p.remove("default");
        }
    }
    serde_json::from_value(v).unwrap_or(schema)
}

/// `echoed!(ScanRequestEcho, ScanRequest)`: the type a status echoes a request as — the same
/// JSON (it derefs to the request), described by [`every_field_required`] of the request's
/// schema, so that the document says of the echo what the answer always holds.
macro_rules! echoed {
    ($echo:ident, $request:ty) => {
        #[doc = concat!("`", stringify!($request), "` as a status echoes it: every field present.")]
        #[derive(Debug, Clone, PartialEq)]
        pub struct $echo(pub $request);

        impl std::ops::Deref for $echo {
            type Target = $request;
            fn deref(&self) -> &$request {
                &self.0
            }
        }

        impl serde::Serialize for $echo {
            fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
                self.0.serialize(serializer)
            }
        }

        impl utoipa::PartialSchema for $echo {
            fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
                $crate::lab::shapes::every_field_required(
                    <$request as utoipa::PartialSchema>::schema(),
                    concat!(
                        "The `",
                        stringify!($request),
                        "` the job was started with, every field present."
                    ),
                )
            }
        }

        impl utoipa::ToSchema for $echo {
            fn name() -> std::borrow::Cow<'static, str> {
                stringify!($echo).into()
            }
            fn schemas(
                schemas: &mut Vec<(
                    String,
                    utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>,
                )>,
            ) {
                <$request as utoipa::ToSchema>::schemas(schemas);
            }
        }
    };
}
pub(crate) use echoed;
