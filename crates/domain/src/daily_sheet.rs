//! The daily report as a printable page and as an XLSX workbook, in a language of
//! the catalogs: the layout of a site's record sheet. Pure, so that the page
//! answers it and the morning's email carries it alike.

use rust_xlsxwriter::{Format, Workbook, XlsxError};

use super::daily::DailyReport;
use super::i18n::{self, Lang};

/// The readings table's columns: each one's catalog key and its cells' text.
fn columns() -> [&'static str; 9] {
    [
        "daily.time",
        "daily.depth",
        "daily.change",
        "daily.day_change",
        "daily.ns",
        "daily.ew",
        "daily.ns_change",
        "daily.ew_change",
        "daily.ks",
    ]
}

/// A row's numbers in the order of [`columns`] after the time (NaN: none).
fn numbers(r: &crate::daily::DailyRow) -> [f64; 8] {
    [
        r.depth_m,
        r.change_m.unwrap_or(f64::NAN),
        r.day_change_m.unwrap_or(f64::NAN),
        r.level_diff_ns_mm,
        r.level_diff_ew_mm,
        r.day_change_ns_mm,
        r.day_change_ew_mm,
        r.ks,
    ]
}

fn state_text(lang: Lang, state: Option<crate::alert::Level>) -> String {
    match state {
        Some(level) => i18n::level_name(lang, level),
        None => i18n::text(lang, "daily.normal").to_string(),
    }
}

/// Text as HTML shows it, also inside a quoted attribute.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The printable page.
pub fn html(report: &DailyReport, lang: Lang) -> String {
    let t = |key: &str| escape(i18n::text(lang, key));
    let mut out = format!(
        "<!doctype html><html lang=\"{}\"><head><meta charset=\"utf-8\"><title>{} {}</title>\
         <style>body{{font-family:sans-serif;font-size:10pt}}table{{border-collapse:collapse}}\
         td,th{{border:1px solid #444;padding:2px 6px;text-align:right}}@page{{size:A4 landscape}}</style>\
         </head><body><h1>{}</h1><p>{}: {} ({}) · {}: {}</p><h2>{}</h2><table><tr>",
        lang.tag(),
        t("daily.title"),
        report.date,
        t("daily.title"),
        t("daily.site"),
        escape(&report.site_name),
        escape(&report.site),
        t("daily.date"),
        report.date,
        t("daily.readings"),
    );
    for key in columns().iter().chain(["daily.observer"].iter()) {
        out.push_str(&format!("<th>{}</th>", t(key)));
    }
    out.push_str("</tr>");
    for r in &report.rows {
        out.push_str(&format!("<tr><td>{}</td>", r.taken_at.format("%H:%M")));
        for v in numbers(r) {
            let cell = if v.is_finite() {
                format!("{v:.3}")
            } else {
                "–".into()
            };
            out.push_str(&format!("<td>{cell}</td>"));
        }
        out.push_str(&format!("<td>{}</td></tr>", escape(&r.observer)));
    }
    out.push_str(&format!(
        "</table><h2>{}</h2><table><tr><th>{}</th><th>{}</th><th>{}</th><th>{}</th></tr>",
        t("daily.alarms"),
        t("daily.kind"),
        t("daily.amber"),
        t("daily.red"),
        t("daily.state")
    ));
    for a in &report.alarms {
        out.push_str(&format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td><td data-kind=\"{}\">{}</td></tr>",
            escape(&i18n::kind_name(lang, a.kind)),
            a.amber.map_or("–".into(), |v| v.to_string()),
            a.red,
            a.kind,
            escape(&state_text(lang, a.state)),
        ));
    }
    out.push_str(&format!("</table><h2>{}</h2><ul>", t("daily.alerts")));
    if report.alerts.is_empty() {
        out.push_str(&format!("<li>{}</li>", t("daily.none")));
    }
    for a in &report.alerts {
        out.push_str(&format!(
            "<li>{} · {} · {}</li>",
            a.raised_at
                .with_timezone(&report.utc_offset)
                .format("%H:%M"),
            escape(&i18n::kind_name(lang, a.kind)),
            escape(&a.message)
        ));
    }
    out.push_str(&format!(
        "</ul><p>{}: {}</p><p>{}: {} &nbsp; {}: ________</p></body></html>",
        t("daily.forecast"),
        report
            .forecast_depth_m
            .map_or("–".into(), |d| format!("{d:.3}")),
        t("daily.signature"),
        escape(&report.observers.join(", ")),
        t("daily.checker"),
    ));
    out
}

/// The workbook: one sheet, the readings from row 4, the alarm values below them.
pub fn xlsx(report: &DailyReport, lang: Lang) -> Result<Vec<u8>, XlsxError> {
    let t = |key: &str| i18n::text(lang, key).to_string();
    let mut book = Workbook::new();
    let bold = Format::new().set_bold();
    let sheet = book.add_worksheet();
    sheet.set_name(report.date.to_string())?;
    sheet.write_string_with_format(0, 0, t("daily.title"), &bold)?;
    sheet.write_string(1, 0, t("daily.site"))?;
    sheet.write_string(1, 1, format!("{} ({})", report.site_name, report.site))?;
    sheet.write_string(1, 2, t("daily.date"))?;
    sheet.write_string(1, 3, report.date.to_string())?;
    for (c, key) in columns()
        .iter()
        .chain(["daily.observer"].iter())
        .enumerate()
    {
        sheet.write_string_with_format(3, c as u16, t(key), &bold)?;
    }
    let mut row = 4;
    for r in &report.rows {
        sheet.write_string(row, 0, r.taken_at.format("%Y-%m-%d %H:%M").to_string())?;
        for (c, v) in numbers(r).into_iter().enumerate() {
            if v.is_finite() {
                sheet.write_number(row, c as u16 + 1, v)?;
            }
        }
        sheet.write_string(row, 9, &r.observer)?;
        row += 1;
    }
    row += 1;
    sheet.write_string_with_format(row, 0, t("daily.alarms"), &bold)?;
    row += 1;
    for (c, key) in ["daily.kind", "daily.amber", "daily.red", "daily.state"]
        .iter()
        .enumerate()
    {
        sheet.write_string_with_format(row, c as u16, t(key), &bold)?;
    }
    for a in &report.alarms {
        row += 1;
        sheet.write_string(row, 0, i18n::kind_name(lang, a.kind))?;
        if let Some(amber) = a.amber {
            sheet.write_number(row, 1, amber)?;
        }
        sheet.write_number(row, 2, a.red)?;
        sheet.write_string(row, 3, state_text(lang, a.state))?;
    }
    row += 2;
    sheet.write_string(row, 0, t("daily.forecast"))?;
    if let Some(d) = report.forecast_depth_m {
        sheet.write_number(row, 1, d)?;
    }
    row += 1;
    sheet.write_string(row, 0, t("daily.alerts"))?;
    sheet.write_number(row, 1, report.alerts.len() as f64)?;
    row += 1;
    sheet.write_string(row, 0, t("daily.signature"))?;
    sheet.write_string(row, 1, report.observers.join(", "))?;
    sheet.write_string(row, 2, t("daily.checker"))?;
    sheet.set_column_width(0, 18)?;
    book.save_to_buffer()
}
