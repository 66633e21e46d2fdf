//! Small multiples: one panel per channel on a grid, the same named lines in the same
//! colours in every panel, each channel's limits drawn as shaded bands.

use super::legend::{draw_row, Entry, Key};
use super::{palette, plot_err, render_atomic, text_available, FAMILY};
use crate::error::{Error, Result};
use plotters::prelude::*;
use std::path::Path;

/// One panel: a channel's lines (line `i` is the chart's `i`-th named line).
#[derive(Clone, Debug)]
pub struct Panel {
    /// Title above the panel (the channel's name).
    pub title: String,
    /// Y axis label, with unit.
    pub y_label: String,
    /// The lines, in the order of [`PanelsSpec::line_names`]; (x, y) points.
    pub lines: Vec<Vec<(f64, f64)>>,
    /// The channel's allowed range (low, high): what lies outside is shaded.
    pub limits: Option<(f64, f64)>,
}

/// Title, x label and line names shared by every panel.
#[derive(Clone, Debug)]
pub struct PanelsSpec<'a> {
    /// Title above the grid.
    pub title: &'a str,
    /// X axis label of every panel, with unit.
    pub x_label: &'a str,
    /// Legend text of line `i` of every panel.
    pub line_names: &'a [&'a str],
}

/// Colour of the band outside a channel's limits.
pub const LIMIT_BAND: RGBColor = RGBColor(250, 212, 212);

/// Most panels of one chart.
pub const MAX_PANELS: usize = 24;
/// Panels per grid row.
const COLUMNS: usize = 3;
/// One panel's size, px.
const CELL: (u32, u32) = (420, 270);
/// Height of the strip above the grid (title and legend), px.
const HEADER: u32 = 74;

/// Rows and columns of the grid that holds `n` panels.
pub fn grid(n: usize) -> (usize, usize) {
    let cols = n.clamp(1, COLUMNS);
    (n.div_ceil(cols), cols)
}

/// Pixel rectangle (left, top, right, bottom) of panel `i` of `n` in the image.
pub fn cell_rect(n: usize, i: usize) -> (u32, u32, u32, u32) {
    let (_, cols) = grid(n);
    let (r, c) = ((i / cols) as u32, (i % cols) as u32);
    let (x, y) = (c * CELL.0, HEADER + r * CELL.1);
    (x, y, x + CELL.0, y + CELL.1)
}

/// The y range of a panel: its lines padded, stretched to show a limit the data comes near.
fn y_range(panel: &Panel, lo: f64, hi: f64) -> (f64, f64) {
    let pad = ((hi - lo) * 0.12).max(0.05);
    let (mut y0, mut y1) = (lo - pad, hi + pad);
    if let Some((low, high)) = panel.limits {
        if low > lo - 4.0 * pad {
            y0 = y0.min(low - pad);
        }
        if high < hi + 4.0 * pad {
            y1 = y1.max(high + pad);
        }
    }
    (y0, y1)
}

fn check(
    spec: &PanelsSpec<'_>,
    panels: &[Panel],
    path: &Path,
) -> Result<Vec<(f64, f64, f64, f64)>> {
    let bad = |why: String| Error::invalid("small_multiples", format!("{}: {why}", path.display()));
    if panels.is_empty() || panels.len() > MAX_PANELS {
        return Err(bad(format!(
            "{} panels (1 to {MAX_PANELS} drawn)",
            panels.len()
        )));
    }
    let mut bounds = Vec::with_capacity(panels.len());
    for p in panels {
        if p.lines.len() != spec.line_names.len() {
            return Err(bad(format!(
                "panel `{}` has {} lines for {} names",
                p.title,
                p.lines.len(),
                spec.line_names.len()
            )));
        }
        if let Some((low, high)) = p.limits {
            if !(low.is_finite() && high.is_finite() && low < high) {
                return Err(bad(format!("panel `{}` has limits {low}..{high}", p.title)));
            }
        }
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (line, name) in p.lines.iter().zip(spec.line_names) {
            if line.is_empty() {
                return Err(bad(format!("panel `{}`: line `{name}` is empty", p.title)));
            }
            for &(x, y) in line {
                if !(x.is_finite() && y.is_finite()) {
                    return Err(bad(format!(
                        "panel `{}`: line `{name}` has the point ({x}, {y})",
                        p.title
                    )));
                }
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        bounds.push((x0, if x1 > x0 { x1 } else { x0 + 1.0 }, y0, y1));
    }
    Ok(bounds)
}

/// Draws `panels` as a grid of small charts with one legend above them and writes a PNG.
/// Every point must be finite; a panel's lines must match `spec.line_names`.
pub fn small_multiples(path: &Path, spec: &PanelsSpec<'_>, panels: &[Panel]) -> Result<()> {
    let bounds = check(spec, panels, path)?;
    let (rows, cols) = grid(panels.len());
    let size = (cols as u32 * CELL.0, HEADER + rows as u32 * CELL.1);
    let text = text_available();
    let mut entries: Vec<Entry> = spec
        .line_names
        .iter()
        .enumerate()
        .map(|(i, name)| Entry {
            name: name.to_string(),
            colour: palette(i),
            key: Key::Line,
        })
        .collect();
    if panels.iter().any(|p| p.limits.is_some()) {
        entries.push(Entry {
            name: "outside the limits".into(),
            colour: LIMIT_BAND,
            key: Key::Swatch,
        });
    }
    render_atomic(path, |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let (header, body) = root.split_vertically(HEADER);
        if text {
            let style = TextStyle::from((FAMILY, 22).into_font()).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Top,
                ),
            );
            header
                .draw(&Text::new(spec.title, (size.0 as i32 / 2, 8), style))
                .map_err(|e| plot_err(path, e))?;
            draw_row(&header, path, &entries, 54)?;
        }
        let cells = body.split_evenly((rows, cols));
        for ((panel, cell), &(x0, x1, lo, hi)) in panels.iter().zip(cells.iter()).zip(&bounds) {
            let (y0, y1) = y_range(panel, lo, hi);
            let mut builder = ChartBuilder::on(cell);
            builder
                .margin(8)
                .x_label_area_size(if text { 36 } else { 4 })
                .y_label_area_size(if text { 58 } else { 4 });
            if text {
                builder.caption(&panel.title, (FAMILY, 16));
            }
            let mut chart = builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| plot_err(path, e))?;
            if let Some((low, high)) = panel.limits {
                for (a, b) in [(y0, low), (high, y1)] {
                    if b > a {
                        chart
                            .draw_series(std::iter::once(Rectangle::new(
                                [(x0, a), (x1, b)],
                                LIMIT_BAND.filled(),
                            )))
                            .map_err(|e| plot_err(path, e))?;
                    }
                }
            }
            let mut mesh = chart.configure_mesh();
            mesh.light_line_style(RGBColor(235, 235, 235));
            if text {
                mesh.x_desc(spec.x_label)
                    .y_desc(&panel.y_label)
                    .x_labels(6)
                    .y_labels(6)
                    .label_style((FAMILY, 12));
            } else {
                mesh.x_labels(0).y_labels(0);
            }
            mesh.draw().map_err(|e| plot_err(path, e))?;
            for (i, line) in panel.lines.iter().enumerate() {
                chart
                    .draw_series(LineSeries::new(
                        line.iter().copied(),
                        palette(i).stroke_width(2),
                    ))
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
    use crate::plot::test_png::{colour_in, read_rgb};

    fn panel(k: usize, limits: Option<(f64, f64)>) -> Panel {
        let line = |offset: f64| -> Vec<(f64, f64)> {
            (0..50)
                .map(|i| (i as f64 * 0.02, (i as f64 * 0.1).sin() + offset + k as f64))
                .collect()
        };
        Panel {
            title: format!("joint {}", k + 1),
            y_label: "angle (rad)".into(),
            lines: vec![line(0.0), line(0.3)],
            limits,
        }
    }

    const NAMES: [&str; 2] = ["expert", "generated"];

    fn spec() -> PanelsSpec<'static> {
        PanelsSpec {
            title: "joints",
            x_label: "time (s)",
            line_names: &NAMES,
        }
    }

    #[test]
    fn grid_holds_every_panel_in_rows_of_three() {
        assert_eq!(grid(9), (3, 3));
        assert_eq!(grid(7), (3, 3));
        assert_eq!(grid(2), (1, 2));
        assert_eq!(cell_rect(9, 4), (420, 74 + 270, 840, 74 + 540));
    }

    #[test]
    fn every_panel_shows_both_lines_in_the_same_colours_and_near_limits_as_bands() {
        let dir = std::env::temp_dir().join(format!("xembody-panels-{}", std::process::id()));
        let path = dir.join("joints.png");
        // Panel k's data spans about k-1..k+1.3: a limit at k+1.2 is shaded, one at k+50 is
        // out of view.
        let panels: Vec<Panel> = (0..9)
            .map(|k| {
                let near = k % 2 == 0;
                let high = k as f64 + if near { 1.2 } else { 50.0 };
                panel(k, Some((k as f64 - 60.0, high)))
            })
            .collect();
        small_multiples(&path, &spec(), &panels).unwrap();
        let image = read_rgb(&path);
        assert_eq!((image.width, image.height), (3 * 420, 74 + 3 * 270));
        for k in 0..9 {
            let rect = cell_rect(9, k);
            assert!(
                colour_in(&image, rect, palette(0)),
                "panel {k}: no expert line"
            );
            assert!(
                colour_in(&image, rect, palette(1)),
                "panel {k}: no generated line"
            );
            assert_eq!(
                colour_in(&image, rect, LIMIT_BAND),
                k % 2 == 0,
                "panel {k}: band drawn only where the limit is near the data"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_input_is_an_error_naming_the_panel() {
        let path = std::env::temp_dir().join("xembody-panels-never.png");
        let err = |panels: &[Panel]| {
            small_multiples(&path, &spec(), panels)
                .unwrap_err()
                .to_string()
        };
        assert!(err(&[]).contains("0 panels"));
        let mut nan = panel(2, None);
        nan.lines[1][3].1 = f64::NAN;
        let e = err(&[panel(0, None), nan]);
        assert!(
            e.contains("joint 3") && e.contains("generated") && e.contains("NaN"),
            "{e}"
        );
        let mut empty = panel(0, None);
        empty.lines[0].clear();
        assert!(err(&[empty]).contains("`expert` is empty"));
        let mut one = panel(0, None);
        one.lines.pop();
        assert!(err(&[one]).contains("1 lines for 2 names"));
        assert!(err(&[panel(0, Some((1.0, f64::NAN)))]).contains("limits"));
        assert!(!path.exists());
    }
}
