//! serde for `f64` that keeps non-finite values: JSON has no infinity or NaN (serde_json would
//! write `null`, which reads back as `None` for an `Option<f64>`), so they are written as the
//! strings `"inf"`, `"-inf"` and `"nan"`. Finite values are plain JSON numbers.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Float {
    Finite(f64),
    NonFinite(NonFinite),
}

#[derive(Serialize, Deserialize)]
enum NonFinite {
    #[serde(rename = "inf")]
    Infinity,
    #[serde(rename = "-inf")]
    NegativeInfinity,
    #[serde(rename = "nan")]
    NaN,
}

impl From<f64> for Float {
    fn from(x: f64) -> Self {
        match x {
            x if x.is_finite() => Float::Finite(x),
            x if x.is_nan() => Float::NonFinite(NonFinite::NaN),
            x if x > 0.0 => Float::NonFinite(NonFinite::Infinity),
            _ => Float::NonFinite(NonFinite::NegativeInfinity),
        }
    }
}

impl From<Float> for f64 {
    fn from(x: Float) -> Self {
        match x {
            Float::Finite(x) => x,
            Float::NonFinite(NonFinite::Infinity) => f64::INFINITY,
            Float::NonFinite(NonFinite::NegativeInfinity) => f64::NEG_INFINITY,
            Float::NonFinite(NonFinite::NaN) => f64::NAN,
        }
    }
}

pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    Float::from(*x).serialize(s)
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Float::deserialize(d).map(f64::from)
}

pub mod option {
    use super::*;

    pub fn serialize<S: Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        x.map(Float::from).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<Float>::deserialize(d).map(|x| x.map(f64::from))
    }
}

pub mod vec {
    use super::*;

    pub fn serialize<S: Serializer>(x: &[f64], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(x.iter().map(|v| Float::from(*v)))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Vec::<Float>::deserialize(d).map(|x| x.into_iter().map(f64::from).collect())
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, Serialize, Deserialize)]
    struct Sample {
        #[serde(with = "super")]
        x: f64,
        #[serde(with = "super::option")]
        y: Option<f64>,
        #[serde(with = "super::vec")]
        z: Vec<f64>,
    }

    #[test]
    fn floats_round_trip_bit_for_bit_including_non_finite_values() {
        let sample = Sample {
            x: 0.1 + 0.2,
            y: Some(f64::NEG_INFINITY),
            z: vec![
                f64::INFINITY,
                f64::NAN,
                -1.234_567_890_123_456_7e-300,
                2.0,
                f64::MAX,
            ],
        };
        let json = serde_json::to_string(&sample).unwrap();
        assert!(
            json.contains("\"-inf\"") && json.contains("\"nan\""),
            "{json}"
        );
        let back: Sample = serde_json::from_str(&json).unwrap();
        assert_eq!(back.x.to_bits(), sample.x.to_bits());
        assert_eq!(back.y, sample.y);
        assert!(back.z[1].is_nan());
        for i in [0, 2, 3, 4] {
            assert_eq!(back.z[i].to_bits(), sample.z[i].to_bits());
        }
        let none: Sample = serde_json::from_str(r#"{"x": 1.0, "y": null, "z": []}"#).unwrap();
        assert_eq!(none.y, None);
    }
}
