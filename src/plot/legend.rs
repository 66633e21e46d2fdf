//! A chart's legend drawn in space reserved beside or above the plot area, so it never
//! covers the data.

use super::{plot_err, FAMILY};
use crate::error::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// How a legend entry's key is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    /// A short line (line charts).
    Line,
    /// A filled square (bars, bands).
    Swatch,
}

/// One legend entry: a coloured key and its text.
#[derive(Clone, Debug)]
pub struct Entry {
    /// Text beside the key.
    pub name: String,
    /// The key's colour.
    pub colour: RGBColor,
    /// The key's shape.
    pub key: Key,
}

/// Legend text size, px.
pub const FONT_PX: u32 = 14;
/// Height of one legend row, px.
const ROW_PX: i32 = 22;
/// Width of a key, px.
const KEY_PX: i32 = 22;

/// Width of the text `text` at the legend's size, px (estimated when the font cannot say).
pub fn text_width(text: &str) -> u32 {
    let estimate = (text.chars().count() as u32 * FONT_PX * 6) / 10;
    let Ok(font) =
        FontDesc::new(FontFamily::Name(FAMILY), FONT_PX as f64, FontStyle::Normal).box_size(text)
    else {
        return estimate;
    };
    font.0.max(1)
}

/// Width a legend column of `entries` needs, px.
pub fn column_width(entries: &[Entry]) -> u32 {
    let widest = entries
        .iter()
        .map(|e| text_width(&e.name))
        .max()
        .unwrap_or(0);
    widest + KEY_PX as u32 + 30
}

fn draw_key<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    path: &Path,
    entry: &Entry,
    (x, y): (i32, i32),
) -> Result<()> {
    match entry.key {
        Key::Line => area
            .draw(&PathElement::new(
                vec![(x, y), (x + KEY_PX, y)],
                entry.colour.stroke_width(3),
            ))
            .map_err(|e| plot_err(path, e))?,
        Key::Swatch => area
            .draw(&Rectangle::new(
                [(x + 4, y - 6), (x + KEY_PX - 4, y + 6)],
                entry.colour.filled(),
            ))
            .map_err(|e| plot_err(path, e))?,
    }
    let style =
        TextStyle::from((FAMILY, FONT_PX).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    area.draw(&Text::new(entry.name.clone(), (x + KEY_PX + 6, y), style))
        .map_err(|e| plot_err(path, e))?;
    Ok(())
}

/// Draws `entries` top-down in `area` (a column reserved right of the plot), starting
/// `top` px down.
pub fn draw_column<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    path: &Path,
    entries: &[Entry],
    top: i32,
) -> Result<()> {
    for (i, entry) in entries.iter().enumerate() {
        draw_key(area, path, entry, (8, top + ROW_PX / 2 + i as i32 * ROW_PX))?;
    }
    Ok(())
}

/// Draws `entries` left to right on one line of `area` (a strip reserved above the plot),
/// centred horizontally, at `y` px down.
pub fn draw_row<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    path: &Path,
    entries: &[Entry],
    y: i32,
) -> Result<()> {
    let widths: Vec<i32> = entries
        .iter()
        .map(|e| (text_width(&e.name) as i32) + KEY_PX + 24)
        .collect();
    let total: i32 = widths.iter().sum();
    let (w, _) = area.dim_in_pixel();
    let mut x = ((w as i32 - total) / 2).max(0);
    for (entry, width) in entries.iter().zip(widths) {
        draw_key(area, path, entry, (x, y))?;
        x += width;
    }
    Ok(())
}
