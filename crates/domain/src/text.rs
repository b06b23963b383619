//! The one rule for text people type (a note, a `client_id`, a reason, a comment, a
//! name): no control characters but tab, line feed and carriage return. Those three
//! are how text is laid out (a note typed on Windows or pasted from a spreadsheet
//! cell has CRLF line ends); the rest are never typed, and PostgreSQL cannot store
//! NUL at all, so one backend would keep what the other refuses.

use caisson_model::ValidationError;

/// `text` of `field`, refused (naming the field and the character) if it holds a
/// control character other than tab, LF or CR.
pub fn check_plain(field: &str, text: &str) -> Result<(), ValidationError> {
    match text
        .char_indices()
        .find(|(_, c)| c.is_control() && !matches!(c, '\t' | '\n' | '\r'))
    {
        None => Ok(()),
        Some((at, c)) => Err(ValidationError::new(
            field,
            format!(
                "holds the control character U+{:04X} at byte {at}; only tab and line breaks are allowed",
                c as u32
            ),
        )),
    }
}

/// Whether a URL path's percent-escapes decode to a control character (`%00`,
/// `%1B`, `%7F`): no id, and no name the service stores, holds one.
pub fn path_has_control(path: &str) -> bool {
    let bytes = path.as_bytes();
    bytes.windows(3).any(|w| {
        w[0] == b'%'
            && std::str::from_utf8(&w[1..])
                .ok()
                .and_then(|hex| u8::from_str_radix(hex, 16).ok())
                .is_some_and(|b| b < 0x20 || b == 0x7f)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tab_and_line_breaks_pass_and_other_control_characters_are_refused() {
        assert_eq!(check_plain("note", "two\tcolumns\r\nand a line\n"), Ok(()));
        assert_eq!(check_plain("note", "dug 2 m³, 天气好"), Ok(()));
        for bad in ["a\u{0}b", "\u{1b}[31m", "x\u{7f}", "\u{85}"] {
            let e = check_plain("note", bad).unwrap_err();
            assert_eq!(e.field, "note");
            assert!(e.message.contains("control character"), "{}", e.message);
        }
    }

    #[test]
    fn a_path_with_an_escaped_control_character_is_found() {
        assert!(path_has_control("/api/v1/sites/a%00b"));
        assert!(path_has_control("/api/v1/tokens/%1b"));
        assert!(!path_has_control("/api/v1/sites/a%20b/readings"));
    }
}
