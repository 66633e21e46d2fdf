//! Horizontal bar charts with intervals: one row per item (a method), one bar per group
//! (a ball) in the group's colour, each with its interval as an error bar.

use super::legend::{draw_row, text_width, Entry, Key};
use super::{palette, plot_err, render_atomic, text_available, FAMILY};
use crate::error::{Error, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// One bar: its value and interval (low <= value <= high), in the chart's x units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntervalBar {
    /// Where the bar ends.
    pub value: f64,
    /// The interval's low end.
    pub low: f64,
    /// The interval's high end.
    pub high: f64,
}

/// One row: a label and one bar per group (None: no number, nothing drawn).
#[derive(Clone, Debug)]
pub struct BarRow {
    /// Text left of the row.
    pub label: String,
    /// The bars, in the order of [`BarSpec::groups`].
    pub bars: Vec<Option<IntervalBar>>,
}

/// Title, axis and groups of a bar chart.
#[derive(Clone, Debug)]
pub struct BarSpec<'a> {
    /// Title above the chart.
    pub title: &'a str,
    /// X axis label, with unit.
    pub x_label: &'a str,
    /// Legend text of each group (bar `j` of every row is group `j`).
    pub groups: &'a [&'a str],
    /// Legend text of the error bars.
    pub interval_name: &'a str,
    /// The x axis range; every value and interval must lie in it.
    pub x_range: (f64, f64),
}

/// Most rows of one chart.
pub const MAX_ROWS: usize = 64;
/// Height of one row, px.
pub const ROW_PX: u32 = 46;
/// Height above the rows (title, legend), px.
const HEADER: u32 = 84;
/// Height below the rows (x axis labels), px.
const FOOTER: u32 = 56;
/// Width of the plot area, px.
pub const PLOT_PX: u32 = 640;
/// Colour of the error bars.
pub const INTERVAL_COLOUR: RGBColor = RGBColor(0, 0, 0);

fn check(path: &Path, spec: &BarSpec<'_>, rows: &[BarRow]) -> Result<()> {
    let bad = |why: String| Error::invalid("bar_chart", format!("{}: {why}", path.display()));
    let (lo, hi) = spec.x_range;
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(bad(format!("x range {lo}..{hi}")));
    }
    if rows.is_empty() || rows.len() > MAX_ROWS {
        return Err(bad(format!("{} rows (1 to {MAX_ROWS} drawn)", rows.len())));
    }
    if spec.groups.is_empty() {
        return Err(bad("no groups".into()));
    }
    for row in rows {
        if row.bars.len() != spec.groups.len() {
            return Err(bad(format!(
                "row `{}` has {} bars for {} groups",
                row.label,
                row.bars.len(),
                spec.groups.len()
            )));
        }
        for (bar, group) in row.bars.iter().zip(spec.groups) {
            let Some(b) = bar else { continue };
            let ordered = b.low <= b.value && b.value <= b.high;
            let inside = [b.low, b.value, b.high]
                .iter()
                .all(|v| (lo..=hi).contains(v));
            if !(ordered && inside) {
                return Err(bad(format!(
                    "row `{}`, {group}: value {} with interval {}..{} (need low <= value <= high within {lo}..{hi})",
                    row.label, b.value, b.low, b.high
                )));
            }
        }
    }
    Ok(())
}

/// Draws `rows` as horizontal bars with error bars and writes a PNG; each bar's value is
/// printed beside its interval. Values must be finite and inside `spec.x_range`.
pub fn bar_chart(path: &Path, spec: &BarSpec<'_>, rows: &[BarRow]) -> Result<()> {
    check(path, spec, rows)?;
    let text = text_available();
    let label_px = if text {
        rows.iter().map(|r| text_width(&r.label)).max().unwrap_or(0) + 24
    } else {
        8
    };
    let size = (
        label_px + PLOT_PX + 70,
        HEADER + rows.len() as u32 * ROW_PX + FOOTER,
    );
    let mut entries: Vec<Entry> = spec
        .groups
        .iter()
        .enumerate()
        .map(|(j, g)| Entry {
            name: g.to_string(),
            colour: palette(j),
            key: Key::Swatch,
        })
        .collect();
    entries.push(Entry {
        name: spec.interval_name.to_string(),
        colour: INTERVAL_COLOUR,
        key: Key::Line,
    });
    let n = rows.len() as f64;
    let groups = spec.groups.len() as f64;
    // Row k (0 = top) spans y in [n-k-1, n-k]; its bars share the middle 76 %.
    let bar_height = 0.76 / groups;
    let bar_span = |k: usize, j: usize| {
        let top = n - k as f64 - 0.12 - j as f64 * bar_height;
        (top - bar_height * 0.92, top)
    };
    render_atomic(path, |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        if text {
            let style =
                TextStyle::from((FAMILY, 22).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
            root.draw(&Text::new(spec.title, (size.0 as i32 / 2, 10), style))
                .map_err(|e| plot_err(path, e))?;
            draw_row(&root, path, &entries, 56)?;
        }
        let (_, body) = root.split_vertically(HEADER - 10);
        let mut chart = ChartBuilder::on(&body)
            .margin_top(10)
            .margin_right(70)
            .x_label_area_size(FOOTER)
            .y_label_area_size(label_px)
            .build_cartesian_2d(spec.x_range.0..spec.x_range.1, 0.0..n)
            .map_err(|e| plot_err(path, e))?;
        let mut mesh = chart.configure_mesh();
        mesh.disable_y_mesh()
            .y_labels(0)
            .light_line_style(RGBColor(235, 235, 235));
        if text {
            mesh.x_desc(spec.x_label)
                .x_label_formatter(&|v| format!("{v:.0}"))
                .label_style((FAMILY, 14));
        } else {
            mesh.x_labels(0);
        }
        mesh.draw().map_err(|e| plot_err(path, e))?;
        for (k, row) in rows.iter().enumerate() {
            for (j, bar) in row.bars.iter().enumerate() {
                let Some(b) = bar else { continue };
                let (y0, y1) = bar_span(k, j);
                let mid = (y0 + y1) / 2.0;
                let cap = (y1 - y0) * 0.3;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(spec.x_range.0, y0), (b.value, y1)],
                        palette(j).filled(),
                    )))
                    .map_err(|e| plot_err(path, e))?;
                let whisker = INTERVAL_COLOUR.stroke_width(2);
                for segment in [
                    vec![(b.low, mid), (b.high, mid)],
                    vec![(b.low, mid - cap), (b.low, mid + cap)],
                    vec![(b.high, mid - cap), (b.high, mid + cap)],
                ] {
                    chart
                        .draw_series(std::iter::once(PathElement::new(segment, whisker)))
                        .map_err(|e| plot_err(path, e))?;
                }
                if text {
                    let (px, py) = chart.backend_coord(&(b.high, mid));
                    let style = TextStyle::from((FAMILY, 12).into_font())
                        .pos(Pos::new(HPos::Left, VPos::Center));
                    root.draw(&Text::new(format!("{:.0}", b.value), (px + 6, py), style))
                        .map_err(|e| plot_err(path, e))?;
                }
            }
            if text {
                let (px, py) = chart.backend_coord(&(spec.x_range.0, n - k as f64 - 0.5));
                let style = TextStyle::from((FAMILY, 14).into_font())
                    .pos(Pos::new(HPos::Right, VPos::Center));
                root.draw(&Text::new(row.label.clone(), (px - 10, py), style))
                    .map_err(|e| plot_err(path, e))?;
            }
        }
        root.present().map_err(|e| plot_err(path, e))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::test_png::{colour_runs, read_rgb};

    fn bar(value: f64) -> Option<IntervalBar> {
        Some(IntervalBar {
            value,
            low: (value - 10.0).max(0.0),
            high: (value + 10.0).min(100.0),
        })
    }

    const GROUPS: [&str; 2] = ["light ball", "tennis ball"];

    fn spec() -> BarSpec<'static> {
        BarSpec {
            title: "success",
            x_label: "success rate (%)",
            groups: &GROUPS,
            interval_name: "95 % interval",
            x_range: (0.0, 100.0),
        }
    }

    #[test]
    fn bar_lengths_are_proportional_to_the_values() {
        let dir = std::env::temp_dir().join(format!("xembody-bars-{}", std::process::id()));
        let path = dir.join("bars.png");
        let rows = vec![
            BarRow {
                label: "A".into(),
                bars: vec![bar(100.0), bar(50.0)],
            },
            BarRow {
                label: "method B".into(),
                bars: vec![bar(25.0), bar(0.0)],
            },
            BarRow {
                label: "C (not reproduced)".into(),
                bars: vec![None, None],
            },
        ];
        bar_chart(&path, &spec(), &rows).unwrap();
        let image = read_rgb(&path);
        assert_eq!(image.height, HEADER + 3 * ROW_PX + FOOTER);
        // Bars, top to bottom: the widest run of the colour in each band of rows holding
        // it. The legend's swatches (12 px) are left out by their width.
        let bars = |j: usize| -> Vec<u32> {
            colour_runs(&image, palette(j))
                .into_iter()
                .filter(|&w| w > 20)
                .collect()
        };
        let light = bars(0);
        let tennis = bars(1);
        assert_eq!(light.len(), 2, "{light:?}");
        assert_eq!(tennis.len(), 1, "a 0 % bar has no length: {tennis:?}");
        let full = light[0] as f64;
        // The plot area is PLOT_PX wide; a 100 % bar spans it to within the axis' pixels.
        assert!((full - PLOT_PX as f64).abs() <= 4.0, "{full}");
        assert!(
            (tennis[0] as f64 - full / 2.0).abs() <= 3.0,
            "{tennis:?} vs {full}"
        );
        assert!((light[1] as f64 - full / 4.0).abs() <= 3.0, "{light:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_input_is_an_error_naming_the_row() {
        let path = std::env::temp_dir().join("xembody-bars-never.png");
        let err = |rows: &[BarRow]| bar_chart(&path, &spec(), rows).unwrap_err().to_string();
        assert!(err(&[]).contains("0 rows"));
        let row = |bars| BarRow {
            label: "Ours".into(),
            bars,
        };
        let nan = Some(IntervalBar {
            value: f64::NAN,
            low: 0.0,
            high: 1.0,
        });
        let e = err(&[row(vec![bar(10.0), nan])]);
        assert!(
            e.contains("`Ours`") && e.contains("tennis ball") && e.contains("NaN"),
            "{e}"
        );
        let outside = Some(IntervalBar {
            value: 50.0,
            low: 60.0,
            high: 70.0,
        });
        assert!(err(&[row(vec![outside, None])]).contains("low <= value <= high"));
        assert!(err(&[row(vec![bar(3.0)])]).contains("1 bars for 2 groups"));
        assert!(!path.exists());
    }
}
