//! Ball detections, as a detector (YOLO-LITE in the paper) writes them: CSV or JSON Lines,
//! one row per camera frame.
//!
//! | field | unit | meaning |
//! |---|---|---|
//! | `timestamp_ms` | ms | exposure time, on the landmarks' clock (required) |
//! | `u`, `v` | px | detected centre, or |
//! | `x0`, `y0`, `x1`, `y1` | px | a box, whose centre is used |
//! | `depth_m` | m | depth of the ball's front surface at the centre; if absent, sampled from the frame's depth image |
//! | `x`, `y`, `z` | m | or the ball centre in the camera's optical frame, instead of a pixel |
//! | `confidence` | 0-1 | detector score; below [`MIN_CONFIDENCE`] the row counts as not seen (default 1) |
//!
//! A frame where the ball was not seen has empty cells (CSV), `null`s or no position
//! fields (JSON Lines), or no row at all. The CSV's first line names its columns, in any
//! order.

use nalgebra::Point3;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{Error, Result};

/// Detections scoring below this are ignored.
pub const MIN_CONFIDENCE: f64 = 0.5;

/// Where a detection puts the ball.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BallMeasurement {
    /// A pixel centre, with the front surface's depth if the detector gave one.
    Pixel { pixel: [f64; 2], depth: Option<f64> },
    /// The centre in the camera's optical frame, m.
    Point(Point3<f64>),
}

/// One detection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallDetection {
    /// Exposure time, s.
    pub time: f64,
    pub measurement: BallMeasurement,
    pub confidence: f64,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct Row {
    timestamp_ms: Option<f64>,
    u: Option<f64>,
    v: Option<f64>,
    x0: Option<f64>,
    y0: Option<f64>,
    x1: Option<f64>,
    y1: Option<f64>,
    depth_m: Option<f64>,
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
    confidence: Option<f64>,
    /// Frame index, if the recorder writes one (not used: the time identifies the frame).
    frame: Option<u64>,
}

/// Reads detections from a `.csv` or `.jsonl` file, in time order; rows where the ball was
/// not seen (or scored below [`MIN_CONFIDENCE`]) are left out. Errors name the file, the
/// row and the field.
pub fn read_detections(path: &Path) -> Result<Vec<BallDetection>> {
    let rows = match path.extension().and_then(|e| e.to_str()) {
        Some("csv") => {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            csv_rows(&text, path)?
        }
        Some("jsonl") => super::json_lines::<Row>(path)?,
        _ => {
            return Err(Error::format(
                path,
                "ball detections must be a .csv or .jsonl file",
            ))
        }
    };
    let mut out: Vec<BallDetection> = Vec::new();
    for (line, row) in rows {
        let at = |reason: String| Error::format(path, format!("line {line}: {reason}"));
        let Some(t) = row.timestamp_ms else {
            return Err(at("no timestamp_ms".into()));
        };
        if !t.is_finite() {
            return Err(at(format!("timestamp_ms is {t}")));
        }
        let time = t / 1000.0;
        if let Some(prev) = out.last() {
            if time <= prev.time {
                return Err(at(format!(
                    "timestamp_ms {t} does not come after the previous detection's {}",
                    prev.time * 1000.0
                )));
            }
        }
        let _ = row.frame;
        let confidence = row.confidence.unwrap_or(1.0);
        let finite = |name: &str, v: Option<f64>| match v {
            Some(v) if !v.is_finite() => Err(at(format!("{name} is {v}"))),
            _ => Ok(v),
        };
        let (u, v) = (finite("u", row.u)?, finite("v", row.v)?);
        let bx = [row.x0, row.y0, row.x1, row.y1];
        let (x, y, z) = (
            finite("x", row.x)?,
            finite("y", row.y)?,
            finite("z", row.z)?,
        );
        let depth = finite("depth_m", row.depth_m)?;
        if depth.is_some_and(|d| d <= 0.0) {
            return Err(at(format!("depth_m is {depth:?}; it must be positive")));
        }
        let measurement =
            match (u, v, bx, x, y, z) {
                (Some(u), Some(v), _, None, None, None) => BallMeasurement::Pixel {
                    pixel: [u, v],
                    depth,
                },
                (None, None, [Some(x0), Some(y0), Some(x1), Some(y1)], None, None, None) => {
                    BallMeasurement::Pixel {
                        pixel: [0.5 * (x0 + x1), 0.5 * (y0 + y1)],
                        depth,
                    }
                }
                (None, None, [None, None, None, None], Some(x), Some(y), Some(z)) => {
                    if z <= 0.0 {
                        return Err(at(format!(
                            "z is {z}: the ball must be in front of the camera"
                        )));
                    }
                    BallMeasurement::Point(Point3::new(x, y, z))
                }
                (None, None, [None, None, None, None], None, None, None) => continue,
                _ => return Err(at(
                    "give either u and v, or x0 y0 x1 y1, or x y z (and leave the others empty)"
                        .into(),
                )),
            };
        if confidence < MIN_CONFIDENCE {
            continue;
        }
        out.push(BallDetection {
            time,
            measurement,
            confidence,
        });
    }
    Ok(out)
}

/// The rows of a CSV file with a header, as [`Row`]s (empty cells are absent values).
fn csv_rows(text: &str, path: &Path) -> Result<Vec<(usize, Row)>> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Ok(Vec::new());
    };
    let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    lines
        .map(|(i, line)| {
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            if cells.len() != columns.len() {
                return Err(Error::format(
                    path,
                    format!(
                        "line {}: {} cells for {} columns",
                        i + 1,
                        cells.len(),
                        columns.len()
                    ),
                ));
            }
            let mut object = BTreeMap::new();
            for (c, cell) in columns.iter().zip(cells) {
                if cell.is_empty() {
                    continue;
                }
                let value: f64 = cell.parse().map_err(|_| {
                    Error::format(
                        path,
                        format!("line {}: {c} is {cell:?}, not a number", i + 1),
                    )
                })?;
                if !value.is_finite() {
                    return Err(Error::format(
                        path,
                        format!("line {}: {c} is {value}", i + 1),
                    ));
                }
                object.insert(c.clone(), value);
            }
            let json = serde_json::to_value(&object)
                .map_err(|e| Error::format(path, format!("line {}: {e}", i + 1)))?;
            serde_json::from_value::<Row>(json)
                .map(|r| (i + 1, r))
                .map_err(|e| Error::format(path, format!("line {}: {e}", i + 1)))
        })
        .collect()
}

/// Writes detections as CSV (pixel centre and depth), atomically.
pub fn write_csv(path: &Path, detections: &[(f64, [f64; 2], f64)]) -> Result<()> {
    let mut text = String::from("timestamp_ms,u,v,depth_m,confidence\n");
    for (t, px, d) in detections {
        text += &format!("{},{},{},{},0.9\n", t * 1000.0, px[0], px[1], d);
    }
    crate::fsutil::write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(name: &str, text: &str) -> Result<Vec<BallDetection>> {
        let dir = std::env::temp_dir().join(format!("xembody-ball-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out = read_detections(&path);
        std::fs::remove_file(&path).unwrap();
        out
    }

    #[test]
    fn csv_and_json_lines_give_the_same_detections() {
        let csv = "timestamp_ms,u,v,depth_m,x,y,z,confidence\n\
                   0,100,200,1.5,,,,0.9\n\
                   16.7,,,,,,,\n\
                   33.3,,,,0.1,0.2,1.4,\n\
                   50,101,201,,,,,0.2\n";
        let jsonl = "{\"timestamp_ms\": 0, \"x0\": 90, \"y0\": 190, \"x1\": 110, \"y1\": 210, \"depth_m\": 1.5, \"confidence\": 0.9}\n\
                     {\"timestamp_ms\": 16.7}\n\
                     {\"timestamp_ms\": 33.3, \"x\": 0.1, \"y\": 0.2, \"z\": 1.4}\n";
        let a = read("b.csv", csv).unwrap();
        let b = read("b.jsonl", jsonl).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 2);
        assert_eq!(
            a[0].measurement,
            BallMeasurement::Pixel {
                pixel: [100.0, 200.0],
                depth: Some(1.5)
            }
        );
    }

    #[test]
    fn bad_rows_name_the_line_and_field() {
        let back = read("t.csv", "timestamp_ms,u,v\n10,1,2\n5,1,2\n").unwrap_err();
        assert!(
            back.to_string().contains("line 3") && back.to_string().contains("after"),
            "{back}"
        );
        let nan = read("n.csv", "timestamp_ms,u,v\n10,NaN,2\n").unwrap_err();
        assert!(
            nan.to_string().contains("line 2") && nan.to_string().contains("u is NaN"),
            "{nan}"
        );
        let both = read(
            "m.jsonl",
            "{\"timestamp_ms\": 1, \"u\": 1, \"v\": 2, \"x\": 0, \"y\": 0, \"z\": 1}\n",
        )
        .unwrap_err();
        assert!(both.to_string().contains("either"), "{both}");
    }
}
