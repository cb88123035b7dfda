//! [`Table`]: aligned plain-text tables for the human-readable output of every subcommand.

/// A text table: a header row and data rows, columns padded to their widest cell. Columns
/// marked numeric are right-aligned, the others left-aligned.
#[derive(Debug, Clone, Default)]
pub struct Table {
    header: Vec<String>,
    numeric: Vec<bool>,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// A table with these column headers; `numeric[k]` right-aligns column k.
    pub fn new(header: &[&str], numeric: &[bool]) -> Self {
        Self {
            header: header.iter().map(|s| s.to_string()).collect(),
            numeric: numeric.to_vec(),
            rows: Vec::new(),
        }
    }

    /// A table without a header row (e.g. a list of key–value pairs).
    pub fn headless(numeric: &[bool]) -> Self {
        Self {
            header: Vec::new(),
            numeric: numeric.to_vec(),
            rows: Vec::new(),
        }
    }

    /// Append a row (cells beyond the header's width are kept, missing ones left blank).
    pub fn row(&mut self, cells: Vec<String>) -> &mut Self {
        self.rows.push(cells);
        self
    }

    /// Render with `indent` leading spaces and two spaces between columns; every line ends
    /// with a newline and has no trailing blanks.
    pub fn render(&self, indent: usize) -> String {
        let ncols = self
            .rows
            .iter()
            .map(Vec::len)
            .chain([self.header.len()])
            .max()
            .unwrap_or(0);
        let mut width = vec![0usize; ncols];
        for row in self.rows.iter().chain([&self.header]) {
            for (k, cell) in row.iter().enumerate() {
                width[k] = width[k].max(cell.chars().count());
            }
        }
        let mut out = String::new();
        let header = (!self.header.is_empty()).then_some(&self.header);
        for row in header.into_iter().chain(self.rows.iter()) {
            let mut line = " ".repeat(indent);
            for (k, w) in width.iter().enumerate() {
                let cell = row.get(k).map_or("", String::as_str);
                let pad = " ".repeat(w - cell.chars().count());
                if k > 0 {
                    line.push_str("  ");
                }
                if self.numeric.get(k).copied().unwrap_or(false) {
                    line.push_str(&pad);
                    line.push_str(cell);
                } else {
                    line.push_str(cell);
                    line.push_str(&pad);
                }
            }
            out.push_str(line.trim_end());
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_align() {
        let mut t = Table::new(&["name", "value"], &[false, true]);
        t.row(vec!["a".into(), "1.5".into()]);
        t.row(vec!["longer".into(), "-10.25".into()]);
        assert_eq!(
            t.render(2),
            "  name     value\n  a          1.5\n  longer  -10.25\n"
        );
    }
}
