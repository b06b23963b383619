//! The few words the backends' SQL says differently.

/// A piece of SQL the backends say differently.
#[derive(Debug, Clone, Copy)]
pub struct Dialect {
    pub sqlite: &'static str,
    pub postgres: &'static str,
}

/// What the elements of a JSON array are read as, in its rows (`key`, `value`).
#[derive(Debug, Clone, Copy)]
pub enum Elements {
    /// Strings and numbers, as their text (SQLite: as themselves).
    Texts,
    /// JSON values, to be taken apart with `->>`.
    Values,
}

impl Elements {
    /// The start of the rows of a JSON array, `key` counted from 0; the array's
    /// expression and [`Elements::end`] follow.
    pub(super) fn start(self) -> Dialect {
        Dialect {
            sqlite: "json_each(",
            postgres: match self {
                Elements::Texts => {
                    "(SELECT value, nth - 1 AS key FROM json_array_elements_text(CAST("
                }
                // `jsonb`: parsed once, where each `->>` of a `json` value
                // parses its text again (a bulk insert takes six from each row).
                Elements::Values => "(SELECT value, nth - 1 AS key FROM jsonb_array_elements(CAST(",
            },
        }
    }

    /// The end of [`Elements::start`], after the array's expression.
    pub(super) fn end(self) -> Dialect {
        Dialect {
            sqlite: ")",
            postgres: match self {
                Elements::Texts => " AS json)) WITH ORDINALITY AS e (value, nth))",
                Elements::Values => " AS jsonb)) WITH ORDINALITY AS e (value, nth))",
            },
        }
    }
}
