//! Latent packets on the air: a small frame with sequence number and CRC-32.
//!
//! | bytes | content |
//! |---|---|
//! | 0 | magic 0x5A |
//! | 1 | kind (1 = latent, f32 values) |
//! | 2..4 | sequence number (u16, little-endian, wraps) |
//! | 4 | number of values n |
//! | 5..5+4n | values, f32 little-endian |
//! | last 4 | CRC-32 of every byte before it |

use crate::crc::crc32;
use crate::layout::MAX_D;

/// First byte of every frame.
pub const FRAME_MAGIC: u8 = 0x5A;
/// Frame kind of a latent packet.
pub const KIND_LATENT: u8 = 1;
/// Bytes of a frame around its values.
pub const FRAME_OVERHEAD: usize = 9;
/// Largest frame this build writes or reads.
pub const MAX_FRAME_LEN: usize = FRAME_OVERHEAD + 4 * MAX_D;

/// What can be wrong with a frame or its buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PacketError {
    /// The output buffer is too small.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        got: usize,
    },
    /// More values than a frame carries.
    TooManyValues {
        /// Values given.
        n: usize,
    },
    /// The frame is shorter than its header says.
    Truncated,
    /// Wrong magic or kind byte.
    NotALatentFrame,
    /// The CRC does not match.
    Corrupted,
    /// A value is not finite.
    NonFinite {
        /// Index of the value.
        index: usize,
    },
}

impl core::fmt::Display for PacketError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PacketError::BufferTooSmall { needed, got } => {
                write!(f, "frame buffer has {got} bytes, needs {needed}")
            }
            PacketError::TooManyValues { n } => write!(f, "{n} values exceed a frame's {MAX_D}"),
            PacketError::Truncated => write!(f, "frame truncated"),
            PacketError::NotALatentFrame => write!(f, "not a latent frame (magic or kind byte)"),
            PacketError::Corrupted => write!(f, "frame CRC mismatch"),
            PacketError::NonFinite { index } => write!(f, "frame value {index} is not finite"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for PacketError {}

/// Frames the latent `z` with sequence number `seq` into `buf`; returns the frame length.
pub fn write_latent_frame(seq: u16, z: &[f32], buf: &mut [u8]) -> Result<usize, PacketError> {
    if z.len() > MAX_D {
        return Err(PacketError::TooManyValues { n: z.len() });
    }
    if let Some(index) = z.iter().position(|v| !v.is_finite()) {
        return Err(PacketError::NonFinite { index });
    }
    let n = FRAME_OVERHEAD + 4 * z.len();
    if buf.len() < n {
        return Err(PacketError::BufferTooSmall { needed: n, got: buf.len() });
    }
    buf[0] = FRAME_MAGIC;
    buf[1] = KIND_LATENT;
    buf[2..4].copy_from_slice(&seq.to_le_bytes());
    buf[4] = z.len() as u8;
    for (chunk, v) in buf[5..n - 4].chunks_exact_mut(4).zip(z) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
    let crc = crc32(&buf[..n - 4]);
    buf[n - 4..n].copy_from_slice(&crc.to_le_bytes());
    Ok(n)
}

/// Reads a latent frame into `z_out`; returns `(sequence number, number of values)`.
pub fn read_latent_frame(frame: &[u8], z_out: &mut [f32]) -> Result<(u16, usize), PacketError> {
    if frame.len() < FRAME_OVERHEAD {
        return Err(PacketError::Truncated);
    }
    if frame[0] != FRAME_MAGIC || frame[1] != KIND_LATENT {
        return Err(PacketError::NotALatentFrame);
    }
    let count = usize::from(frame[4]);
    let n = FRAME_OVERHEAD + 4 * count;
    if frame.len() < n {
        return Err(PacketError::Truncated);
    }
    let stored = u32::from_le_bytes([frame[n - 4], frame[n - 3], frame[n - 2], frame[n - 1]]);
    if crc32(&frame[..n - 4]) != stored {
        return Err(PacketError::Corrupted);
    }
    if z_out.len() < count {
        return Err(PacketError::BufferTooSmall { needed: count, got: z_out.len() });
    }
    for (i, chunk) in frame[5..n - 4].chunks_exact(4).enumerate() {
        let v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        if !v.is_finite() {
            return Err(PacketError::NonFinite { index: i });
        }
        z_out[i] = v;
    }
    Ok((u16::from_le_bytes([frame[2], frame[3]]), count))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_damage() {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = write_latent_frame(65535, &[0.25, 0.5], &mut buf).unwrap();
        assert_eq!(n, FRAME_OVERHEAD + 8);
        let mut z = [0f32; 4];
        assert_eq!(read_latent_frame(&buf[..n], &mut z), Ok((65535, 2)));
        assert_eq!(&z[..2], &[0.25, 0.5]);
        for i in 0..n {
            let mut bad = buf;
            bad[i] ^= 0x10;
            assert!(read_latent_frame(&bad[..n], &mut z).is_err(), "flip at byte {i} not caught");
        }
        assert_eq!(read_latent_frame(&buf[..n - 1], &mut z), Err(PacketError::Truncated));
        assert_eq!(
            write_latent_frame(0, &[0.0; 2], &mut buf[..10]),
            Err(PacketError::BufferTooSmall { needed: 17, got: 10 })
        );
        assert_eq!(write_latent_frame(0, &[f32::NAN], &mut buf), Err(PacketError::NonFinite { index: 0 }));
    }
}
