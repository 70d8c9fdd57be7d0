//! The paper's Table 1: localisation percentages per method and threshold pair, rows grouped in
//! sections, rendered for a terminal, as Markdown and as CSV.

use crate::EvalError;
use crate::metrics::{Evaluation, csv_field};

/// How one evaluated method appears in the table.
#[derive(Debug, Clone, PartialEq)]
pub struct RowSpec {
    /// Method name in the [`Evaluation`].
    pub method: String,
    /// Text shown in the row (the paper shows "DensePV" under the "w/ scan-graph" section).
    pub label: String,
    /// Section header, such as "w/o scan-graph", "w/ scan-graph", "trained", "oracle".
    pub section: String,
    /// Oracle rows are shown but never marked best: they use the ground truth.
    pub is_oracle: bool,
    /// Why the method has no score for any candidate (an input is missing): the row shows
    /// "n/a" and the reason is noted under the table.
    pub missing: Option<String>,
    /// Queries whose top-1 was one of several candidates with exactly the same score.
    pub tied_top1: Option<usize>,
}

impl RowSpec {
    /// A row labelled with the method name; the section label "oracle" (any case) marks an oracle row.
    pub fn new(method: &str, section: &str) -> Self {
        RowSpec {
            method: method.to_string(),
            label: method.to_string(),
            section: section.to_string(),
            is_oracle: section.eq_ignore_ascii_case("oracle"),
            missing: None,
            tied_top1: None,
        }
    }

    /// Shows the row under another label.
    pub fn label(mut self, label: &str) -> Self {
        self.label = label.to_string();
        self
    }

    /// Marks the row as an oracle (excluded from the best-value marking) or not.
    pub fn oracle(mut self, is_oracle: bool) -> Self {
        self.is_oracle = is_oracle;
        self
    }

    /// Shows the row as "n/a" (no score for any candidate), noting why under the table; rows
    /// with the same reason share one note.
    pub fn missing(mut self, why: &str) -> Self {
        self.missing = Some(why.to_string());
        self
    }

    /// The number of tied top-1 picks (the CSV's `tied_top1` column).
    pub fn tied_top1(mut self, n: usize) -> Self {
        self.tied_top1 = Some(n);
        self
    }
}

/// What a table cell shows for a method without any score.
pub const NOT_AVAILABLE: &str = "n/a";

/// One row: the percentages as shown (rounded to one decimal) and which are the column's best.
#[derive(Debug, Clone, PartialEq)]
pub struct TableRow {
    pub method: String,
    pub label: String,
    pub is_oracle: bool,
    /// Unrounded percentages, one per column.
    pub percent: Vec<f64>,
    /// Whether the value is the best (after rounding to one decimal) among non-oracle rows.
    pub best: Vec<bool>,
    /// Why the row is "n/a" (never marked best), if it is.
    pub missing: Option<String>,
    pub tied_top1: Option<usize>,
}

/// Rows under one section header, in the order given.
#[derive(Debug, Clone, PartialEq)]
pub struct TableSection {
    pub label: String,
    pub rows: Vec<TableRow>,
}

/// A rendered-ready Table 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// Column headers such as "[0.25, 5]", one per threshold pair.
    pub columns: Vec<String>,
    /// Threshold pairs `(metres, degrees)` of the columns.
    pub thresholds: Vec<(f64, f64)>,
    /// Sections in the order of their first appearance in the row specs.
    pub sections: Vec<TableSection>,
    /// Number of ground-truth queries behind every percentage.
    pub num_queries: usize,
    /// Lines printed under the table (terminal and Markdown): one `n/a: …` line per reason a
    /// row is n/a, then whatever the caller adds (ties, the submission's method, …).
    pub notes: Vec<String>,
}

/// The column header of a threshold pair as the paper writes it: metres with two decimals, degrees
/// without trailing zeros, e.g. `[0.25, 5]`, `[1.00, 10]`, `[0.50, 2.5]`.
pub fn column_label(position_m: f64, orientation_deg: f64) -> String {
    format!("[{position_m:.2}, {}]", trim_number(orientation_deg))
}

fn trim_number(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_string() } else { s.to_string() }
}

/// A percentage as the table shows it: one decimal.
fn shown(v: f64) -> String {
    format!("{v:.1}")
}

/// Builds the table from an evaluation; rows follow `rows`, grouped by section in the order each
/// section first appears. Methods of the evaluation that `rows` does not list are left out.
pub fn build_table(evaluation: &Evaluation, rows: &[RowSpec]) -> Result<Table, EvalError> {
    let mut sections: Vec<TableSection> = Vec::new();
    for (i, spec) in rows.iter().enumerate() {
        if rows[..i].iter().any(|r| r.method == spec.method) {
            return Err(EvalError::DuplicateMethod(spec.method.clone()));
        }
        let m = evaluation.method(&spec.method).ok_or_else(|| EvalError::UnknownMethod(spec.method.clone()))?;
        let row = TableRow {
            method: spec.method.clone(),
            label: spec.label.clone(),
            is_oracle: spec.is_oracle,
            percent: m.localised_percent.clone(),
            best: vec![false; m.localised_percent.len()],
            missing: spec.missing.clone(),
            tied_top1: spec.tied_top1,
        };
        match sections.iter_mut().find(|s| s.label == spec.section) {
            Some(s) => s.rows.push(row),
            None => sections.push(TableSection { label: spec.section.clone(), rows: vec![row] }),
        }
    }
    // Best per column compares the shown (rounded) values, so equal-looking entries are all marked.
    for col in 0..evaluation.thresholds.len() {
        let best = sections
            .iter()
            .flat_map(|s| &s.rows)
            .filter(|r| !r.is_oracle && r.missing.is_none())
            .map(|r| shown(r.percent[col]))
            .max_by(|a, b| a.parse::<f64>().unwrap_or(0.0).total_cmp(&b.parse::<f64>().unwrap_or(0.0)));
        if let Some(best) = best {
            for row in sections.iter_mut().flat_map(|s| &mut s.rows).filter(|r| !r.is_oracle && r.missing.is_none()) {
                row.best[col] = shown(row.percent[col]) == best;
            }
        }
    }
    let mut notes: Vec<String> = Vec::new();
    for why in rows.iter().filter_map(|r| r.missing.as_deref()) {
        let line = format!("{NOT_AVAILABLE}: {why}");
        if !notes.contains(&line) {
            notes.push(line);
        }
    }
    Ok(Table {
        columns: evaluation.thresholds.iter().map(|&(m, d)| column_label(m, d)).collect(),
        thresholds: evaluation.thresholds.clone(),
        sections,
        num_queries: evaluation.num_queries,
        notes,
    })
}

impl TableRow {
    /// The cell text of a column: the percentage with one decimal, or "n/a".
    fn cell(&self, col: usize) -> String {
        if self.missing.is_some() { NOT_AVAILABLE.to_string() } else { shown(self.percent[col]) }
    }
}

const METHOD_HEADER: &str = "Method";

impl Table {
    /// Aligned plain text: a header, a line per section, best values followed by `*`.
    pub fn to_terminal(&self) -> String {
        let width = |s: &str| s.chars().count();
        let label_w = self
            .sections
            .iter()
            .flat_map(|s| s.rows.iter().map(|r| width(&r.label)).chain([width(&s.label) + 6]))
            .chain([width(METHOD_HEADER)])
            .max()
            .unwrap_or(0);
        // Each cell is the right-aligned number plus one marker character (`*` or space).
        let col_w: Vec<usize> = self.columns.iter().map(|c| width(c).max(6)).collect();
        let total = label_w + col_w.iter().map(|w| w + 3).sum::<usize>();
        let mut out = String::new();
        out.push_str(&pad_right(METHOD_HEADER, label_w));
        for (c, w) in self.columns.iter().zip(&col_w) {
            out.push_str(&format!("  {c:>w$} "));
        }
        out = out.trim_end().to_string();
        out.push('\n');
        out.push_str(&"-".repeat(total));
        out.push('\n');
        for section in &self.sections {
            out.push_str(&format!("-- {} --\n", section.label));
            for row in &section.rows {
                let mut line = pad_right(&row.label, label_w);
                for (col, (best, w)) in row.best.iter().zip(&col_w).enumerate() {
                    line.push_str(&format!("  {:>w$}{}", row.cell(col), if *best { "*" } else { " " }));
                }
                out.push_str(line.trim_end());
                out.push('\n');
            }
        }
        out.push_str(&"-".repeat(total));
        out.push('\n');
        out.push_str(&format!(
            "% of {} queries localised within [m, deg]; * best per column (oracle rows excluded)\n",
            self.num_queries
        ));
        for note in &self.notes {
            out.push_str(note);
            out.push('\n');
        }
        out
    }

    /// A Markdown table: section rows in bold, best values in bold.
    pub fn to_markdown(&self) -> String {
        let mut out = format!("| {METHOD_HEADER} |");
        for c in &self.columns {
            out.push_str(&format!(" {} |", md_escape(c)));
        }
        out.push_str("\n|:---|");
        out.push_str(&"---:|".repeat(self.columns.len()));
        out.push('\n');
        for section in &self.sections {
            out.push_str(&format!("| **{}** |", md_escape(&section.label)));
            out.push_str(&" |".repeat(self.columns.len()));
            out.push('\n');
            for row in &section.rows {
                out.push_str(&format!("| {} |", md_escape(&row.label)));
                for (col, best) in row.best.iter().enumerate() {
                    if *best {
                        out.push_str(&format!(" **{}** |", row.cell(col)));
                    } else {
                        out.push_str(&format!(" {} |", row.cell(col)));
                    }
                }
                out.push('\n');
            }
        }
        out.push_str(&format!(
            "\nPercentage of {} queries localised within [metres, degrees]; best non-oracle value per column in bold.\n",
            self.num_queries
        ));
        for note in &self.notes {
            out.push_str(&format!("\n{}\n", md_escape(note)));
        }
        out
    }

    /// CSV: `section,method,<one column per threshold>,queries,tied_top1,note`; threshold
    /// columns are named `within_<m>m_<deg>deg` and hold percentages with one decimal, like the
    /// other renderings, or "n/a" for a method without any score, whose `note` says why;
    /// `tied_top1` is the number of tied top-1 picks where the caller gave it.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("section,method");
        for &(m, d) in &self.thresholds {
            out.push_str(&format!(",within_{m:.2}m_{}deg", trim_number(d)));
        }
        out.push_str(",queries,tied_top1,note\n");
        for section in &self.sections {
            for row in &section.rows {
                out.push_str(&csv_field(&section.label));
                out.push(',');
                out.push_str(&csv_field(&row.label));
                for col in 0..row.percent.len() {
                    out.push(',');
                    out.push_str(&row.cell(col));
                }
                let tied = row.tied_top1.map(|n| n.to_string()).unwrap_or_default();
                let note = row.missing.as_deref().map(csv_field).unwrap_or_default();
                out.push_str(&format!(",{},{tied},{note}\n", self.num_queries));
            }
        }
        out
    }
}

fn pad_right(s: &str, w: usize) -> String {
    let n = s.chars().count();
    format!("{s}{}", " ".repeat(w.saturating_sub(n)))
}

fn md_escape(s: &str) -> String {
    s.replace('|', "\\|")
}
