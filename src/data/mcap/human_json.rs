//! Human frames as JSON messages with a JSON Schema, so Foxglove can plot every channel.
//!
//! A frame is one flat object whose keys are the human channel names
//! (`{"shoulder_x": 0.12, ..., "ball_z": 1.31}`). Values are written as the shortest
//! decimal that reads back to the same f32 and parsed straight to f32 (serde_json's
//! `float_roundtrip`), so files round-trip bit-exactly.

use serde::de::{self, MapAccess, Visitor};
use serde::ser::SerializeMap;
use std::fmt;

use crate::data::channels::{HUMAN_ANGLES, HUMAN_CHANNELS, HUMAN_DIM};

/// Schema name of a human frame.
pub const HUMAN_FRAME: &str = "xembody.HumanFrame";
/// Schema encoding of JSON Schemas.
pub const JSONSCHEMA: &str = "jsonschema";
/// Message encoding of JSON messages.
pub const JSON: &str = "json";

/// The JSON Schema (draft 2020-12) of a human frame.
pub fn human_frame_schema() -> String {
    let mut properties = serde_json::Map::new();
    for (i, name) in HUMAN_CHANNELS.iter().enumerate() {
        let unit = if HUMAN_ANGLES.contains(&i) {
            "rad"
        } else {
            "m"
        };
        properties.insert(
            name.to_string(),
            serde_json::json!({ "type": "number", "description": format!("{name}, {unit}") }),
        );
    }
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": HUMAN_FRAME,
        "description": "One frame of a human toss-and-catch demonstration: keypoint positions (m, camera frame), joint flexion angles (rad), ball position (m)",
        "type": "object",
        "properties": properties,
        "required": HUMAN_CHANNELS,
        "additionalProperties": false
    })
    .to_string()
}

struct FrameRef<'a>(&'a [f32]);

impl serde::Serialize for FrameRef<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(HUMAN_DIM))?;
        for (name, v) in HUMAN_CHANNELS.iter().zip(self.0) {
            map.serialize_entry(name, v)?;
        }
        map.end()
    }
}

/// Appends the JSON text of one frame (`HUMAN_DIM` finite values) to `out`.
pub fn encode_frame(frame: &[f32], out: &mut Vec<u8>) -> serde_json::Result<()> {
    serde_json::to_writer(out, &FrameRef(frame))
}

struct Frame([f32; HUMAN_DIM]);

impl<'de> serde::Deserialize<'de> for Frame {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_map(FrameVisitor)
    }
}

struct FrameVisitor;

impl<'de> Visitor<'de> for FrameVisitor {
    type Value = Frame;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "an object with the {HUMAN_DIM} human channels as numbers"
        )
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Frame, A::Error> {
        let mut values = [0.0f32; HUMAN_DIM];
        let mut seen = [false; HUMAN_DIM];
        while let Some(key) = map.next_key::<std::borrow::Cow<'de, str>>()? {
            let i = HUMAN_CHANNELS
                .iter()
                .position(|c| *c == key)
                .ok_or_else(|| de::Error::custom(format!("unknown channel `{key}`")))?;
            if seen[i] {
                return Err(de::Error::custom(format!("channel `{key}` appears twice")));
            }
            values[i] = map.next_value()?;
            seen[i] = true;
        }
        if let Some(i) = seen.iter().position(|s| !s) {
            return Err(de::Error::custom(format!(
                "channel `{}` is missing",
                HUMAN_CHANNELS[i]
            )));
        }
        Ok(Frame(values))
    }
}

/// Parses one frame's JSON text into the channel values, in channel order.
pub fn decode_frame(json: &[u8]) -> serde_json::Result<[f32; HUMAN_DIM]> {
    serde_json::from_slice::<Frame>(json).map(|f| f.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn frames_round_trip_bit_exactly_including_awkward_floats() {
        let mut rng = Rng::new(4);
        let mut buf = Vec::new();
        for k in 0..20_000 {
            let frame: Vec<f32> = (0..HUMAN_DIM)
                .map(|i| match (k + i) % 5 {
                    // Random bit patterns (finite), subnormals, extremes, ordinary values.
                    0 => f32::from_bits(rng.next_u64() as u32 & 0xBFFF_FFFF),
                    1 => f32::from_bits(rng.below(1 << 23) as u32 + 1),
                    2 => [f32::MAX, f32::MIN_POSITIVE, -0.0, 1e-45, 16_777_217.0][i % 5],
                    _ => rng.range(-3.0, 3.0) as f32,
                })
                .collect();
            buf.clear();
            encode_frame(&frame, &mut buf).unwrap();
            let back = decode_frame(&buf).unwrap();
            for (a, b) in back.iter().zip(&frame) {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{b:e} came back as {a:e} from {}",
                    String::from_utf8_lossy(&buf)
                );
            }
        }
    }

    #[test]
    fn bad_frames_name_the_channel() {
        let mut buf = Vec::new();
        encode_frame(&[1.0; HUMAN_DIM], &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let missing = text.replace("\"ball_z\":1.0", "\"ball_w\":1.0");
        assert!(decode_frame(missing.as_bytes())
            .unwrap_err()
            .to_string()
            .contains("ball_w"));
        let null = text.replace("\"elbow_x\":1.0", "\"elbow_x\":null");
        assert!(decode_frame(null.as_bytes()).is_err());
        let schema: serde_json::Value = serde_json::from_str(&human_frame_schema()).unwrap();
        assert_eq!(schema["required"].as_array().unwrap().len(), HUMAN_DIM);
        assert_eq!(
            schema["properties"]["wrist_angle"]["description"],
            "wrist_angle, rad"
        );
    }
}
