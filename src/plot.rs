//! Charts written to PNG (plotters' bitmap backend), atomically.
//!
//! Text needs a TrueType font: the first of a few common system fonts found (DejaVu,
//! Liberation) is registered once. Without one, charts are still drawn, without labels.

use crate::error::{Error, Result};
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

pub mod bars;
pub mod legend;
pub mod panels;

use legend::{column_width, draw_column, Entry, Key};

/// Font family name the charts use once a font is registered.
pub(crate) const FAMILY: &str = "sans-serif";

const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers a system font with plotters once; whether text can be drawn.
pub fn text_available() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| {
        for path in FONT_CANDIDATES {
            if let Ok(bytes) = std::fs::read(path) {
                // Leaked once per process: plotters keeps fonts for the program's life.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// One named line of (x, y) points.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Points in drawing order.
    pub points: Vec<(f64, f64)>,
}

/// Axis labels and scale of a chart.
#[derive(Clone, Debug)]
pub struct ChartSpec<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// X axis label (with unit).
    pub x_label: &'a str,
    /// Y axis label (with unit).
    pub y_label: &'a str,
    /// Logarithmic y axis (non-positive values are dropped; a range within one decade is
    /// drawn linear, as a log axis would have no tick labels there).
    pub log_y: bool,
}

/// The colour of series `i`: 16 distinct colours, enough for the nine loss terms and for
/// the 14 lines of expert-vs-generated joint plots, before they repeat.
pub fn palette(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 16] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
        RGBColor(0, 0, 0),
        RGBColor(0, 0, 128),
        RGBColor(0, 100, 0),
        RGBColor(200, 160, 0),
        RGBColor(0, 128, 128),
        RGBColor(190, 0, 190),
    ];
    COLOURS[i % COLOURS.len()]
}

/// Renders to a temporary file beside `path`, then renames it into place.
pub fn render_atomic(path: &Path, draw: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let name = path.file_name().ok_or_else(|| {
        Error::invalid("plot path", format!("{} has no file name", path.display()))
    })?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}.png",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result =
        draw(&tmp).and_then(|_| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

pub(crate) fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::format(path, format!("drawing chart: {e}"))
}

/// A labelled instant drawn as a vertical line across a line chart (a release, a catch).
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    /// Where, in x units.
    pub x: f64,
    /// Text beside the line's top.
    pub label: String,
}

/// Height of one row of marker labels above the plot, px.
const MARKER_ROW_PX: i32 = 18;

/// Colour of [`Marker`] lines and labels.
pub const MARKER_COLOUR: RGBColor = RGBColor(90, 90, 90);

/// A tick label with three significant digits and no trailing zeros ("0.7", "2.5",
/// "100"), or in exponent form far from 1: the axis's own formatting printed the binary
/// rounding of log-scale ticks ("0.70000000001") and clipped it at the plot's edge.
pub fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || !a.is_finite() {
        return if a == 0.0 { "0".into() } else { format!("{v}") };
    }
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let decimals = (2 - a.log10().floor() as i32).clamp(0, 5) as usize;
    let text = format!("{v:.decimals$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// Draws the mesh, the lines and the markers on a built chart (linear or log y).
fn finish_chart<'a, Y>(
    mut chart: ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
    path: &Path,
    spec: &ChartSpec<'_>,
    series: &[Series],
    markers: &[Marker],
    root: &DrawingArea<BitMapBackend<'a>, Shift>,
    keep: &dyn Fn(f64) -> bool,
) -> Result<()>
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let text = text_available();
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(spec.x_label)
            .y_desc(spec.y_label)
            .x_label_formatter(&|v| tick_label(*v))
            .y_label_formatter(&|v| tick_label(*v))
            .label_style((FAMILY, 14));
    } else {
        mesh.disable_x_mesh()
            .disable_y_mesh()
            .x_labels(0)
            .y_labels(0);
    }
    mesh.draw().map_err(|e| plot_err(path, e))?;
    for (i, s) in series.iter().enumerate() {
        let colour = palette(i);
        let line: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|&(x, y)| x.is_finite() && keep(y))
            .collect();
        if let [only] = line[..] {
            // One point makes no line: drawn as a dot, so it is seen.
            chart
                .draw_series(std::iter::once(Circle::new(only, 5, colour.filled())))
                .map_err(|e| plot_err(path, e))?;
        } else {
            chart
                .draw_series(LineSeries::new(line, colour.stroke_width(2)))
                .map_err(|e| plot_err(path, e))?;
        }
    }
    let (y_lo, y_hi) = (chart.y_range().start, chart.y_range().end);
    let area = chart.plotting_area().strip_coord_spec();
    for (i, m) in markers.iter().enumerate() {
        let (px, top) = chart.backend_coord(&(m.x, y_hi));
        let (_, bottom) = chart.backend_coord(&(m.x, y_lo));
        let (ox, oy) = area.get_base_pixel();
        let (px, top, bottom) = (px - ox, top - oy, bottom - oy);
        // Dashes: 6 px drawn, 4 px left out.
        let mut y = top;
        while y < bottom {
            area.draw(&PathElement::new(
                vec![(px, y), (px, (y + 6).min(bottom))],
                MARKER_COLOUR.stroke_width(2),
            ))
            .map_err(|e| plot_err(path, e))?;
            y += 10;
        }
        if text {
            // In the strip reserved above the plot (so no label covers a line), one row
            // per marker, so labels of close instants do not overlap.
            // Centred on its line, or beside it near the plot's edges (so it is not cut).
            let (width, _) = area.dim_in_pixel();
            let h = if px < width as i32 / 7 {
                HPos::Left
            } else if px > width as i32 * 6 / 7 {
                HPos::Right
            } else {
                HPos::Center
            };
            let style = TextStyle::from((FAMILY, 14).into_font())
                .color(&MARKER_COLOUR)
                .pos(Pos::new(h, VPos::Bottom));
            let row = (markers.len() - i) as i32;
            root.draw(&Text::new(
                m.label.clone(),
                (px + ox, top + oy - 4 - MARKER_ROW_PX * (row - 1)),
                style,
            ))
            .map_err(|e| plot_err(path, e))?;
        }
    }
    Ok(())
}

/// Draws `series` as lines on one chart and writes it to `path` as PNG; the legend is in
/// a column right of the plot, so it never covers a line.
pub fn line_chart(path: &Path, spec: &ChartSpec<'_>, series: &[Series]) -> Result<()> {
    line_chart_marked(path, spec, series, &[])
}

/// [`line_chart`] with `markers` drawn as labelled vertical lines.
pub fn line_chart_marked(
    path: &Path,
    spec: &ChartSpec<'_>,
    series: &[Series],
    markers: &[Marker],
) -> Result<()> {
    let keep = |y: f64| y.is_finite() && (!spec.log_y || y > 0.0);
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|&(x, y)| x.is_finite() && keep(y))
        .collect();
    if pts.is_empty() {
        return Err(Error::invalid(
            "line_chart",
            format!("{}: no finite points to draw", path.display()),
        ));
    }
    if let Some(m) = markers.iter().find(|m| !m.x.is_finite()) {
        return Err(Error::invalid(
            "line_chart",
            format!("{}: marker `{}` is at x = {}", path.display(), m.label, m.x),
        ));
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in &pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    for m in markers {
        x0 = x0.min(m.x);
        x1 = x1.max(m.x);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        // One value: centred, not on an edge of the plot.
        let (v, d) = (y0, y0.abs().max(1.0) * 0.05);
        (y0, y1) = (v - d, v + d);
        if spec.log_y && y0 <= 0.0 {
            y0 = v / 2.0;
        }
    }
    // A log axis within one decade gets no tick labels: such a range is drawn linear.
    let log_y = spec.log_y && y1 >= 10.0 * y0;
    let text = text_available();
    let entries: Vec<Entry> = series
        .iter()
        .enumerate()
        .map(|(i, s)| Entry {
            name: s.name.clone(),
            colour: palette(i),
            key: Key::Line,
        })
        .collect();
    let legend_width = if text { column_width(&entries) } else { 0 };
    let plot_width = 900;
    let size = (plot_width + legend_width, 540);
    render_atomic(path, |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let (plot_area, legend_area) = root.split_horizontally(plot_width);
        let mut builder = ChartBuilder::on(&plot_area);
        builder
            .margin(16)
            .x_label_area_size(if text { 40 } else { 8 })
            .y_label_area_size(if text { 70 } else { 8 });
        if text && !markers.is_empty() {
            // The caption drawn here, and a strip below it kept free for marker labels.
            let style =
                TextStyle::from((FAMILY, 22).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
            plot_area
                .draw(&Text::new(spec.title, (plot_width as i32 / 2, 12), style))
                .map_err(|e| plot_err(path, e))?;
            builder.margin_top(46 + 4 + MARKER_ROW_PX as u32 * markers.len() as u32);
        } else if text {
            builder.caption(spec.title, (FAMILY, 22));
        }
        if text {
            // Below the caption, level with the top of the plot area.
            draw_column(&legend_area, path, &entries, 50)?;
        }
        if log_y {
            let chart = builder
                .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                .map_err(|e| plot_err(path, e))?;
            finish_chart(chart, path, spec, series, markers, &root, &keep)?;
        } else {
            let chart = builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| plot_err(path, e))?;
            finish_chart(chart, path, spec, series, markers, &root, &keep)?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
        Ok(())
    })
}

/// Draws `groups` as coloured point clouds (e.g. a t-SNE embedding) and writes a PNG.
pub fn scatter_chart(path: &Path, title: &str, groups: &[Series]) -> Result<()> {
    let pts: Vec<(f64, f64)> = groups
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    if pts.is_empty() {
        return Err(Error::invalid(
            "scatter_chart",
            format!("{}: no finite points to draw", path.display()),
        ));
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in &pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let pad = |lo: f64, hi: f64| {
        let d = (hi - lo).max(1e-9) * 0.05;
        (lo - d)..(hi + d)
    };
    let text = text_available();
    render_atomic(path, |tmp| {
        let root = BitMapBackend::new(tmp, (700, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
        let mut builder = ChartBuilder::on(&root);
        builder.margin(16);
        if text {
            builder.caption(title, (FAMILY, 22));
        }
        let mut chart = builder
            .build_cartesian_2d(pad(x0, x1), pad(y0, y1))
            .map_err(|e| plot_err(path, e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .disable_y_mesh()
            .x_labels(0)
            .y_labels(0)
            .draw()
            .map_err(|e| plot_err(path, e))?;
        for (i, g) in groups.iter().enumerate() {
            let colour = palette(i);
            let drawn = chart
                .draw_series(
                    g.points
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y), 3, colour.mix(0.6).filled())),
                )
                .map_err(|e| plot_err(path, e))?;
            if text {
                drawn
                    .label(g.name.clone())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 4, colour.filled()));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font((FAMILY, 14))
                .draw()
                .map_err(|e| plot_err(path, e))?;
        }
        root.present().map_err(|e| plot_err(path, e))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_short() {
        let cases = [
            (0.0, "0"),
            (0.7000000000000001, "0.7"),
            (2.5, "2.5"),
            (100.0, "100"),
            (900.0, "900"),
            (0.04, "0.04"),
            (-1.76, "-1.76"),
            (0.123456, "0.123"),
            (12345.0, "12345"),
            (2e-5, "2.0e-5"),
            (3e6, "3.0e6"),
        ];
        for (v, want) in cases {
            assert_eq!(tick_label(v), want, "{v}");
        }
    }

    #[test]
    fn line_chart_writes_a_png_and_rejects_empty_input() {
        let dir = std::env::temp_dir().join(format!("xembody-plot-{}", std::process::id()));
        let path = dir.join("curve.png");
        let s = Series {
            name: "loss".into(),
            points: (1..50).map(|i| (i as f64, 1.0 / i as f64)).collect(),
        };
        let spec = ChartSpec {
            title: "t",
            x_label: "step",
            y_label: "loss",
            log_y: true,
        };
        line_chart(&path, &spec, &[s]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let empty = Series {
            name: "nan".into(),
            points: vec![(0.0, f64::NAN)],
        };
        assert!(line_chart(&path, &spec, &[empty]).is_err());
        let marker = Marker {
            x: f64::NAN,
            label: "release".into(),
        };
        let one = Series {
            name: "one".into(),
            points: vec![(0.0, 1.0)],
        };
        let e = line_chart_marked(&path, &spec, &[one], &[marker])
            .unwrap_err()
            .to_string();
        assert!(e.contains("marker `release`"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// PNG reading for the chart tests: the pixels a chart wrote.
#[cfg(test)]
pub(crate) mod test_png {
    use plotters::style::RGBColor;
    use std::path::Path;

    /// An 8-bit RGB image.
    pub struct Rgb {
        pub width: u32,
        pub height: u32,
        pub pixels: Vec<u8>,
    }

    /// Decodes the PNG at `path` (RGB or RGBA, 8 bits).
    pub fn read_rgb(path: &Path) -> Rgb {
        let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        let channels = info.color_type.samples();
        assert!(channels >= 3 && info.bit_depth == png::BitDepth::Eight);
        let pixels = buf[..info.buffer_size()]
            .chunks(channels)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        Rgb {
            width: info.width,
            height: info.height,
            pixels,
        }
    }

    fn at(image: &Rgb, x: u32, y: u32) -> RGBColor {
        let i = 3 * (y as usize * image.width as usize + x as usize);
        let p = &image.pixels[i..i + 3];
        RGBColor(p[0], p[1], p[2])
    }

    /// Whether a pixel of `colour` lies in the rectangle (left, top, right, bottom).
    pub fn colour_in(image: &Rgb, (l, t, r, b): (u32, u32, u32, u32), colour: RGBColor) -> bool {
        (t..b.min(image.height)).any(|y| (l..r.min(image.width)).any(|x| at(image, x, y) == colour))
    }

    /// Bands of consecutive image rows holding `colour`, top to bottom: the most pixels of
    /// it in one row of each band.
    pub fn colour_runs(image: &Rgb, colour: RGBColor) -> Vec<u32> {
        let mut bands = Vec::new();
        let mut current: Option<u32> = None;
        for y in 0..image.height {
            let count = (0..image.width)
                .filter(|&x| at(image, x, y) == colour)
                .count() as u32;
            match (count, current) {
                (0, Some(widest)) => {
                    bands.push(widest);
                    current = None;
                }
                (0, None) => {}
                (c, w) => current = Some(w.unwrap_or(0).max(c)),
            }
        }
        bands.extend(current);
        bands
    }
}
