//! Compact binary encoding of [`EventSignals`] for the `event_signals` table.
//!
//! An event holds six f32 traces of ~1,000 samples; as JSON that is ~60 kB and NaN (an invalid
//! sample) cannot be represented. The blob is little-endian: magic `BWS1`, `start_ns: i64`,
//! `sample_rate_hz: u32`, then six f32 arrays (weighing_sum, weighing_fit, acceleration,
//! acceleration_fit, fad[0], fad[1]) and one f64 array (axle_samples), each as `len: u32` followed
//! by its values. NaN and infinities round-trip bit for bit.

use super::StoreError;
use crate::model::EventSignals;

/// The `format` column value of blobs written by [`encode_signals`].
pub const SIGNALS_FORMAT: i64 = 1;

const MAGIC: &[u8; 4] = b"BWS1";

/// Encodes signals as the version-1 blob.
pub fn encode_signals(s: &EventSignals) -> Vec<u8> {
    let f32_len = s.weighing_sum.len()
        + s.weighing_fit.len()
        + s.acceleration.len()
        + s.acceleration_fit.len()
        + s.fad[0].len()
        + s.fad[1].len();
    let mut out = Vec::with_capacity(16 + 7 * 4 + 4 * f32_len + 8 * s.axle_samples.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&s.start_ns.to_le_bytes());
    out.extend_from_slice(&s.sample_rate_hz.to_le_bytes());
    for arr in [
        &s.weighing_sum,
        &s.weighing_fit,
        &s.acceleration,
        &s.acceleration_fit,
        &s.fad[0],
        &s.fad[1],
    ] {
        out.extend_from_slice(&(arr.len() as u32).to_le_bytes());
        for v in arr.iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out.extend_from_slice(&(s.axle_samples.len() as u32).to_le_bytes());
    for v in &s.axle_samples {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], StoreError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| {
                StoreError::CorruptSignals(format!(
                    "blob ends at byte {} but {} more bytes were expected at {}",
                    self.buf.len(),
                    n,
                    self.pos
                ))
            })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u32(&mut self) -> Result<u32, StoreError> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }

    fn f32s(&mut self) -> Result<Vec<f32>, StoreError> {
        let n = self.u32()? as usize;
        let bytes = self.take(n.saturating_mul(4))?;
        Ok(bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
            .collect())
    }
}

/// Decodes a blob written by [`encode_signals`]; a truncated or foreign blob is an error.
pub fn decode_signals(buf: &[u8]) -> Result<EventSignals, StoreError> {
    let mut r = Reader { buf, pos: 0 };
    if r.take(4)? != MAGIC {
        return Err(StoreError::CorruptSignals("bad magic".into()));
    }
    let start_ns = i64::from_le_bytes(r.take(8)?.try_into().expect("8 bytes"));
    let sample_rate_hz = r.u32()?;
    let weighing_sum = r.f32s()?;
    let weighing_fit = r.f32s()?;
    let acceleration = r.f32s()?;
    let acceleration_fit = r.f32s()?;
    let fad0 = r.f32s()?;
    let fad1 = r.f32s()?;
    let n = r.u32()? as usize;
    let axle_samples = r
        .take(n.saturating_mul(8))?
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    if r.pos != buf.len() {
        return Err(StoreError::CorruptSignals(format!(
            "{} trailing bytes",
            buf.len() - r.pos
        )));
    }
    Ok(EventSignals {
        start_ns,
        sample_rate_hz,
        weighing_sum,
        weighing_fit,
        acceleration,
        acceleration_fit,
        fad: [fad0, fad1],
        axle_samples,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> EventSignals {
        EventSignals {
            start_ns: -1_234_567_890_123,
            sample_rate_hz: 512,
            weighing_sum: vec![1.0e-6, f32::NAN, -3.5],
            weighing_fit: vec![0.5],
            acceleration: vec![f32::INFINITY, 0.0],
            acceleration_fit: vec![],
            fad: [vec![1.0, 2.0], vec![3.0]],
            axle_samples: vec![10.25, 99.5],
        }
    }

    #[test]
    fn round_trip_keeps_nan_bits_and_size_is_exact() {
        let s = sample();
        let blob = encode_signals(&s);
        // 4 magic + 8 start + 4 rate + 7 length words + 9 f32 + 2 f64 (hand count).
        assert_eq!(blob.len(), 4 + 8 + 4 + 7 * 4 + 9 * 4 + 2 * 8);
        let back = decode_signals(&blob).unwrap();
        assert!(back.weighing_sum[1].is_nan());
        assert_eq!(back.weighing_sum[0], s.weighing_sum[0]);
        assert_eq!(back.acceleration, s.acceleration);
        assert_eq!(back.fad, s.fad);
        assert_eq!(back.axle_samples, s.axle_samples);
        assert_eq!(back.start_ns, s.start_ns);
    }

    #[test]
    fn truncated_blob_is_an_error_not_a_panic() {
        let blob = encode_signals(&sample());
        for cut in [0, 3, 10, blob.len() - 1] {
            assert!(matches!(
                decode_signals(&blob[..cut]),
                Err(StoreError::CorruptSignals(_))
            ));
        }
        let mut long = blob.clone();
        long.push(0);
        assert!(decode_signals(&long).is_err());
    }
}
