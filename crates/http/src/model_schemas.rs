//! The OpenAPI schemas of the model's types, here so that the model names no web
//! crate. build.rs copies each type the model reads or writes with serde into a
//! module of `copies` (its doc comments and serde attributes, all that utoipa's
//! derive reads); each copy derives `ToSchema`, and the model's type takes its
//! copy's schema, so the two cannot differ.

use std::borrow::Cow;

use utoipa::openapi::RefOr;
use utoipa::openapi::schema::Schema;
use utoipa::{PartialSchema, ToSchema};

// Only their schemas are used: a copy is never made, and its file's imports are
// copied whether its types name them or not.
#[allow(dead_code, unused_imports)]
mod copies {
    include!(concat!(env!("OUT_DIR"), "/model_copies.rs"));
}

/// `ToSchema` for each `caisson_model::<module>::<Type>`, as its copy has it.
macro_rules! schema_of_copy {
    ($($module:ident::$name:ident),* $(,)?) => {$(
        impl PartialSchema for caisson_model::$module::$name {
            fn schema() -> RefOr<Schema> {
                <copies::$module::$name as PartialSchema>::schema()
            }
        }

        impl ToSchema for caisson_model::$module::$name {
            fn name() -> Cow<'static, str> {
                <copies::$module::$name as ToSchema>::name()
            }

            fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
                <copies::$module::$name as ToSchema>::schemas(schemas)
            }
        }
    )*};
}

include!(concat!(env!("OUT_DIR"), "/model_schemas.rs"));
