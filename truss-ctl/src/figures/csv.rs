//! CSV output: the data behind every figure, one header row then one row per record.

use std::fmt::Write as _;
use std::path::Path;

use super::FigureError;

/// Writes `rows` under `header` to `path` as CSV (RFC 4180: comma-separated, fields quoted
/// when they hold a comma, quote or line break; `\n` line ends). Every row must have
/// `header.len()` fields. The parent directory must exist.
pub fn write_csv(path: &Path, header: &[&str], rows: &[Vec<String>]) -> Result<(), FigureError> {
    if let Some((i, row)) = rows
        .iter()
        .enumerate()
        .find(|(_, row)| row.len() != header.len())
    {
        return Err(FigureError::new(
            path,
            format!(
                "CSV row {i} has {} fields but the header has {}",
                row.len(),
                header.len()
            ),
        ));
    }
    let mut text = String::new();
    push_record(&mut text, header.iter().copied());
    for row in rows {
        push_record(&mut text, row.iter().map(String::as_str));
    }
    std::fs::write(path, text).map_err(|e| FigureError::new(path, format!("cannot write CSV: {e}")))
}

fn push_record<'a>(text: &mut String, fields: impl Iterator<Item = &'a str>) {
    for (i, field) in fields.enumerate() {
        if i > 0 {
            text.push(',');
        }
        if field.contains([',', '"', '\n', '\r']) {
            let _ = write!(text, "\"{}\"", field.replace('"', "\"\""));
        } else {
            text.push_str(field);
        }
    }
    text.push('\n');
}

/// `v` as a CSV number that parses back to the same `f64`: plain notation for
/// 1e-4 ≤ |v| < 1e15 (and 0), scientific otherwise; `NaN`, `inf`, `-inf` as Rust prints them.
pub(crate) fn num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-4..1e15).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip() {
        for v in [0.0, 0.1, -2.5, 1e-7, 3.0e20, 123456.789, f64::MIN_POSITIVE] {
            let s = num(v);
            assert_eq!(s.parse::<f64>().ok(), Some(v), "{s}");
        }
        assert_eq!(num(f64::NAN), "NaN");
    }

    #[test]
    fn fields_with_commas_and_quotes_are_quoted() {
        let mut text = String::new();
        push_record(&mut text, ["a,b", "say \"hi\"", "plain"].into_iter());
        assert_eq!(text, "\"a,b\",\"say \"\"hi\"\"\",plain\n");
    }
}
