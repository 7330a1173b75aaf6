//! A study's report as data: Markdown sections, figures and every number, so one study function
//! produces what `bridgewatch study` writes (report.md, one SVG per figure, report.json) and what
//! a test asserts on, without the study touching the file system.
//!
//! Figures are rendered to SVG strings here with plotters (pure; the CLI writes the files).

use std::collections::BTreeMap;

use plotters::prelude::*;
use serde::Serialize;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SeriesStyle {
    Line,
    Points,
    /// Points joined by a line.
    LinePoints,
}

/// One series of a figure: (x, y) pairs in the axis units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Series {
    pub label: String,
    pub style: SeriesStyle,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(label: impl Into<String>, style: SeriesStyle, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            style,
            points,
        }
    }
}

/// One figure: an x–y chart with units on both axes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Figure {
    /// File stem (`gvw_std_vs_loss` → `gvw_std_vs_loss.svg`); lower-case, `[a-z0-9_]`.
    pub name: String,
    pub title: String,
    /// Axis labels with units, e.g. `"stiffness loss, %"`.
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

impl Figure {
    pub fn new(
        name: impl Into<String>,
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            name: name.into(),
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
        }
    }

    pub fn with(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }

    /// The figure as an SVG document (900 × 500 px).
    pub fn to_svg(&self) -> Result<String, String> {
        let mut out = String::new();
        {
            let root = SVGBackend::with_string(&mut out, (900, 500)).into_drawing_area();
            draw(self, &root).map_err(|e| format!("figure {}: {e}", self.name))?;
            root.present()
                .map_err(|e| format!("figure {}: {e}", self.name))?;
        }
        Ok(out)
    }
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        (0.0, 1.0)
    } else if !(lo < hi) {
        let d = if lo == 0.0 { 1.0 } else { 0.05 * lo.abs() };
        (lo - d, hi + d)
    } else {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    }
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

fn draw(fig: &Figure, root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>) -> DrawResult {
    root.fill(&WHITE)?;
    let pts = || fig.series.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = span(pts().map(|p| p.0));
    let (y0, y1) = span(pts().map(|p| p.1));
    let mut chart = ChartBuilder::on(root)
        .caption(&fig.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(fig.x_label.as_str())
        .y_desc(fig.y_label.as_str())
        .draw()?;
    for (i, s) in fig.series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let finite: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        if matches!(s.style, SeriesStyle::Line | SeriesStyle::LinePoints) {
            chart
                .draw_series(LineSeries::new(finite.clone(), colour.stroke_width(2)))?
                .label(s.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        if matches!(s.style, SeriesStyle::Points | SeriesStyle::LinePoints) {
            let anno =
                chart.draw_series(finite.iter().map(|p| Circle::new(*p, 3, colour.filled())))?;
            if s.style == SeriesStyle::Points {
                anno.label(s.label.as_str())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 3, colour.filled()));
            }
        }
    }
    if fig.series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// A study's whole output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The study's name (`bias`, `stiffness`, …).
    pub study: String,
    pub title: String,
    /// What was run: seeds, counts, site, road — echoed into the JSON.
    pub parameters: BTreeMap<String, serde_json::Value>,
    /// Markdown body (no top-level heading; `to_markdown` adds it), in order.
    pub sections: Vec<(String, String)>,
    pub figures: Vec<Figure>,
    /// Every figure of the study by name (`std_slope_pct_per_3pct`), for the JSON and the tests.
    pub numbers: BTreeMap<String, serde_json::Value>,
}

impl Report {
    pub fn new(study: impl Into<String>, title: impl Into<String>) -> Self {
        Self {
            study: study.into(),
            title: title.into(),
            parameters: BTreeMap::new(),
            sections: Vec::new(),
            figures: Vec::new(),
            numbers: BTreeMap::new(),
        }
    }

    pub fn parameter(&mut self, key: &str, value: impl Serialize) {
        self.parameters.insert(
            key.to_string(),
            serde_json::to_value(value).unwrap_or(serde_json::Value::Null),
        );
    }

    pub fn number(&mut self, key: &str, value: impl Serialize) {
        self.numbers.insert(
            key.to_string(),
            serde_json::to_value(value).unwrap_or(serde_json::Value::Null),
        );
    }

    /// A number previously recorded with [`Report::number`], as f64.
    pub fn get(&self, key: &str) -> Option<f64> {
        self.numbers.get(key).and_then(serde_json::Value::as_f64)
    }

    pub fn section(&mut self, heading: impl Into<String>, markdown: impl Into<String>) {
        self.sections.push((heading.into(), markdown.into()));
    }

    pub fn figure(&mut self, figure: Figure) {
        self.figures.push(figure);
    }

    /// The Markdown report; figures are linked as `<name>.svg` next to it.
    pub fn to_markdown(&self) -> String {
        let mut md = format!("# {}\n\n", self.title);
        if !self.parameters.is_empty() {
            md.push_str("| parameter | value |\n|---|---|\n");
            for (k, v) in &self.parameters {
                md.push_str(&format!("| {k} | {} |\n", compact(v)));
            }
            md.push('\n');
        }
        for (h, body) in &self.sections {
            md.push_str(&format!("## {h}\n\n{}\n\n", body.trim_end()));
        }
        if !self.figures.is_empty() {
            md.push_str("## Figures\n\n");
            for f in &self.figures {
                md.push_str(&format!("![{}]({}.svg)\n\n", f.title, f.name));
            }
        }
        md
    }

    /// The JSON report: parameters, numbers and every figure's data.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
}

fn compact(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_renders_to_svg_with_its_labels_and_a_report_round_trips() {
        let fig = Figure::new("line", "A line", "x, m", "y, kN")
            .with(Series::new(
                "y = 2x",
                SeriesStyle::LinePoints,
                vec![(0.0, 0.0), (1.0, 2.0), (2.0, f64::NAN), (3.0, 6.0)],
            ))
            .with(Series::new("empty", SeriesStyle::Points, vec![]));
        let svg = fig.to_svg().unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40]);
        for s in ["A line", "x, m", "y, kN", "y = 2x"] {
            assert!(svg.contains(s), "missing {s}");
        }
        let mut r = Report::new("demo", "Demo study");
        r.parameter("seeds", [1, 2, 3]);
        r.number("slope", 2.0);
        r.section("Result", "The slope is 2.");
        r.figure(fig);
        assert_eq!(r.get("slope"), Some(2.0));
        let md = r.to_markdown();
        assert!(md.contains("# Demo study") && md.contains("![A line](line.svg)"));
        assert!(md.contains("| seeds | [1,2,3] |"));
        let j = r.to_json();
        assert_eq!(j["numbers"]["slope"], 2.0);
        assert_eq!(j["figures"][0]["series"][0]["points"][1][1], 2.0);
    }
}
