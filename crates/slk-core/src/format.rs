//! The `.slk` model file (docs/method.md): little-endian header, f32 sections, CRC-32.
//!
//! | bytes | content |
//! |---|---|
//! | 0..4 | magic `SLKM` |
//! | 4..6 | format version (u16): 2 with the plant block, else 1 (both read) |
//! | 6..8 | flags (u16; bit 0: LSK block present; bit 1: plant block present, version 2) |
//! | 8..12 | total file length in bytes (u32), CRC included |
//! | 12..20 | p, q, d, h1 (u16 each) |
//! | 20.. | every [`Section`] in order, f32 little-endian (LSK sections only with flag bit 0, plant sections only with bit 1) |
//! | last 4 | CRC-32 (IEEE) of every byte before it |
//!
//! Checks run in this order, each with its own error: length of the header, magic, version,
//! flags, stated length against the bytes given (truncated / trailing), CRC, dimensions and
//! capacity, the length the dimensions imply against the stated one, finiteness and scales.

use crate::crc::crc32;
use crate::error::ModelError;
use crate::layout::{Dims, Layout, MAX_PARAMS, Section};
use crate::model::Model;

/// File magic.
pub const MAGIC: [u8; 4] = *b"SLKM";
/// The newest format version this build writes and reads (a model without the plant block is
/// written as version 1, which every earlier reader reads).
pub const VERSION: u16 = 2;
/// Flag bit: the LSK block is present.
pub const FLAG_LSK: u16 = 1;
/// Flag bit: the decoded controllers' plant block is present (version 2).
pub const FLAG_PLANT: u16 = 2;
/// Bytes before the first section.
pub const HEADER_LEN: usize = 20;
const CRC_LEN: usize = 4;

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// File length of a model with these dimensions.
pub fn file_len(dims: &Dims, lsk: bool, plant: bool) -> usize {
    HEADER_LEN + 4 * dims.param_count(lsk, plant) + CRC_LEN
}

impl Model {
    /// Loads a model from the bytes of a `.slk` file (no allocation; works without std).
    pub fn from_bytes(bytes: &[u8]) -> Result<Model, ModelError> {
        let got = bytes.len();
        if got < HEADER_LEN + CRC_LEN {
            return Err(ModelError::Truncated { needed: HEADER_LEN + CRC_LEN, got });
        }
        let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
        if magic != MAGIC {
            return Err(ModelError::BadMagic { found: magic });
        }
        let version = u16_at(bytes, 4);
        if !(1..=VERSION).contains(&version) {
            return Err(ModelError::UnsupportedVersion { found: version, supported: VERSION });
        }
        let flags = u16_at(bytes, 6);
        let known = if version >= 2 { FLAG_LSK | FLAG_PLANT } else { FLAG_LSK };
        if flags & !known != 0 {
            return Err(ModelError::UnknownFlags { flags });
        }
        let stated = u32_at(bytes, 8) as usize;
        if got < stated {
            return Err(ModelError::Truncated { needed: stated, got });
        }
        if got > stated {
            return Err(ModelError::TrailingBytes { expected: stated, got });
        }
        let body = &bytes[..got - CRC_LEN];
        let stored = u32_at(bytes, got - CRC_LEN);
        let computed = crc32(body);
        if stored != computed {
            return Err(ModelError::Corrupted { stored, computed });
        }
        let dims = Dims {
            p: usize::from(u16_at(bytes, 12)),
            q: usize::from(u16_at(bytes, 14)),
            d: usize::from(u16_at(bytes, 16)),
            h1: usize::from(u16_at(bytes, 18)),
        };
        dims.validate()?;
        let has_lsk = flags & FLAG_LSK != 0;
        let has_plant = flags & FLAG_PLANT != 0;
        let count = dims.param_count(has_lsk, has_plant);
        if count > MAX_PARAMS {
            return Err(ModelError::Capacity { needed: count, max: MAX_PARAMS });
        }
        let implied = file_len(&dims, has_lsk, has_plant);
        if implied != stated {
            return Err(ModelError::DimensionMismatch { implied, stated });
        }
        let mut params = [0f32; MAX_PARAMS];
        for (v, chunk) in params.iter_mut().zip(body[HEADER_LEN..].chunks_exact(4)) {
            *v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
        }
        Model::from_params(dims, has_lsk, has_plant, Layout::new(&dims, has_lsk, has_plant), params)
    }

    /// Length of this model's file.
    pub fn encoded_len(&self) -> usize {
        file_len(&self.dims(), self.has_lsk(), self.has_plant())
    }

    /// Writes the file into `buf` (exactly [`Model::encoded_len`] bytes; no allocation).
    pub fn write_into(&self, buf: &mut [u8]) -> Result<usize, ModelError> {
        let n = self.encoded_len();
        crate::error::check_len("buf", buf.len(), n)?;
        let d = self.dims();
        let flags = if self.has_lsk() { FLAG_LSK } else { 0 } | if self.has_plant() { FLAG_PLANT } else { 0 };
        let version: u16 = if self.has_plant() { 2 } else { 1 };
        buf[0..4].copy_from_slice(&MAGIC);
        buf[4..6].copy_from_slice(&version.to_le_bytes());
        buf[6..8].copy_from_slice(&flags.to_le_bytes());
        buf[8..12].copy_from_slice(&(n as u32).to_le_bytes());
        for (i, v) in [d.p, d.q, d.d, d.h1].into_iter().enumerate() {
            buf[12 + 2 * i..14 + 2 * i].copy_from_slice(&(v as u16).to_le_bytes());
        }
        for (chunk, v) in buf[HEADER_LEN..n - CRC_LEN].chunks_exact_mut(4).zip(self.stored()) {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        let crc = crc32(&buf[..n - CRC_LEN]);
        buf[n - CRC_LEN..n].copy_from_slice(&crc.to_le_bytes());
        Ok(n)
    }

    /// The file as bytes.
    #[cfg(feature = "alloc")]
    pub fn to_bytes(&self) -> alloc::vec::Vec<u8> {
        let mut v = alloc::vec![0u8; self.encoded_len()];
        self.write_into(&mut v).expect("buffer has the encoded length");
        v
    }

    /// Writes the file atomically (temporary file beside it, then rename).
    #[cfg(feature = "std")]
    pub fn save(&self, path: &std::path::Path) -> Result<(), ModelError> {
        use std::io::Write;
        let io =
            |e: std::io::Error| ModelError::Io { path: path.display().to_string(), message: e.to_string() };
        let name = path.file_name().ok_or_else(|| ModelError::Io {
            path: path.display().to_string(),
            message: "not a file path".into(),
        })?;
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
        let tmp = dir.join(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id()));
        let res = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&self.to_bytes())?;
            f.sync_all()?;
            std::fs::rename(&tmp, path)
        })();
        if res.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        res.map_err(io)
    }

    /// Reads a `.slk` file.
    #[cfg(feature = "std")]
    pub fn load(path: &std::path::Path) -> Result<Model, ModelError> {
        let bytes = std::fs::read(path)
            .map_err(|e| ModelError::Io { path: path.display().to_string(), message: e.to_string() })?;
        Model::from_bytes(&bytes)
    }
}

/// Helper for tests and tools: which section and index a byte offset of a file falls in.
pub fn locate(dims: &Dims, lsk: bool, offset: usize) -> Option<(Section, usize)> {
    let layout = Layout::new(dims, lsk, false);
    let idx = offset.checked_sub(HEADER_LEN)? / 4;
    Section::ALL
        .into_iter()
        .find(|s| layout.range(*s).contains(&idx))
        .map(|s| (s, idx - layout.range(s).start))
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::testing::random_model;

    fn dims() -> Dims {
        Dims { p: 4, q: 1, d: 2, h1: 32 }
    }

    /// Recomputes the CRC so that a deliberate header edit is seen by the later checks.
    fn fix_crc(b: &mut [u8]) {
        let n = b.len();
        let c = crc32(&b[..n - 4]);
        b[n - 4..].copy_from_slice(&c.to_le_bytes());
    }

    #[test]
    fn round_trip_is_bit_exact_with_and_without_lsk() {
        for lsk in [false, true] {
            let m = random_model(Dims { d: 4, ..dims() }, lsk, 7);
            let bytes = m.to_bytes();
            assert_eq!(bytes.len(), m.encoded_len());
            let back = Model::from_bytes(&bytes).unwrap();
            assert_eq!(back, m);
            let bits = |m: &Model| m.stored().iter().map(|v| v.to_bits()).collect::<std::vec::Vec<_>>();
            assert_eq!(bits(&back), bits(&m));
            assert_eq!(back.koopman_a(), m.koopman_a());
            assert_eq!(back.to_bytes(), bytes);
        }
    }

    #[test]
    fn the_plant_block_is_version_2_and_a_model_without_it_stays_version_1() {
        let m = random_model(Dims { d: 2, ..dims() }, true, 5);
        let v1 = m.to_bytes();
        assert_eq!(u16_at(&v1, 4), 1, "without the plant block the file is what version-1 readers read");
        let dm = m.dims();
        let a: std::vec::Vec<f32> = (0..dm.p * dm.p).map(|i| 0.5 + i as f32 * 0.01).collect();
        let b: std::vec::Vec<f32> = (0..dm.p * dm.q).map(|i| 0.1 * i as f32).collect();
        let k: std::vec::Vec<f32> = (0..dm.q * dm.p).map(|i| -(i as f32)).collect();
        let with = m.with_plant(&a, &b, &k).unwrap();
        let v2 = with.to_bytes();
        assert_eq!((u16_at(&v2, 4), u16_at(&v2, 6)), (2, FLAG_LSK | FLAG_PLANT));
        assert_eq!(v2.len(), v1.len() + 4 * (a.len() + b.len() + k.len()));
        let back = Model::from_bytes(&v2).unwrap();
        assert_eq!(back, with);
        assert_eq!(back.plant(), Some((&a[..], &b[..], &k[..])));
        assert_eq!(back.to_bytes(), v2);
        // Everything else is the model without the block: same encoder, decoder and pair.
        let (mut z1, mut z2) = ([0f32; 2], [0f32; 2]);
        m.encode(&[0.1, 0.2, 0.3, 0.4], &mut z1).unwrap();
        back.encode(&[0.1, 0.2, 0.3, 0.4], &mut z2).unwrap();
        assert_eq!(z1, z2);
        assert_eq!(back.koopman_a(), m.koopman_a());
        assert!(Model::from_bytes(&v1).unwrap().plant().is_none());
        // The plant flag in a version-1 header is unknown there.
        let mut b1 = v2.clone();
        b1[4] = 1;
        fix_crc(&mut b1);
        assert!(matches!(Model::from_bytes(&b1), Err(ModelError::UnknownFlags { .. })));
        // A plant block of the wrong size or with a NaN names its section.
        assert!(m.with_plant(&a[1..], &b, &k).unwrap_err().to_string().contains("plant.a"));
        let mut nan = k.clone();
        nan[2] = f32::NAN;
        assert_eq!(m.with_plant(&a, &b, &nan), Err(ModelError::NonFinite { section: "plant.k", index: 2 }));
    }

    #[test]
    fn every_damage_has_its_own_error() {
        let m = random_model(dims(), true, 3);
        let good = m.to_bytes();
        let n = good.len();
        // Truncated: header missing, or body cut short.
        assert!(matches!(Model::from_bytes(&good[..10]), Err(ModelError::Truncated { needed: 24, got: 10 })));
        assert!(matches!(Model::from_bytes(&good[..n - 9]), Err(ModelError::Truncated { .. })));
        // Trailing bytes.
        let mut long = good.clone();
        long.push(0);
        assert!(matches!(Model::from_bytes(&long), Err(ModelError::TrailingBytes { .. })));
        // Wrong magic, wrong version, unknown flags.
        let mut b = good.clone();
        b[0] = b'X';
        assert!(matches!(Model::from_bytes(&b), Err(ModelError::BadMagic { .. })));
        let mut b = good.clone();
        b[4] = 9;
        assert_eq!(Model::from_bytes(&b), Err(ModelError::UnsupportedVersion { found: 9, supported: 2 }));
        let mut b = good.clone();
        b[4] = 0;
        assert_eq!(Model::from_bytes(&b), Err(ModelError::UnsupportedVersion { found: 0, supported: 2 }));
        let mut b = good.clone();
        b[6] = 0x83;
        assert!(matches!(Model::from_bytes(&b), Err(ModelError::UnknownFlags { .. })));
        // Any flipped bit in the body is caught by the CRC.
        for at in [HEADER_LEN, HEADER_LEN + 100, n - 5] {
            let mut b = good.clone();
            b[at] ^= 0x01;
            assert!(matches!(Model::from_bytes(&b), Err(ModelError::Corrupted { .. })), "byte {at}");
        }
        // Inconsistent dimensions: d edited to 3 (CRC fixed), so the stated length no longer fits.
        let mut b = good.clone();
        b[16] = 3;
        fix_crc(&mut b);
        assert!(matches!(Model::from_bytes(&b), Err(ModelError::DimensionMismatch { .. })));
        // Out-of-range dimension.
        let mut b = good.clone();
        b[16] = 0;
        fix_crc(&mut b);
        assert_eq!(Model::from_bytes(&b), Err(ModelError::BadDimension { field: "d", value: 0, max: 16 }));
        // A NaN weight, written with a valid CRC, names its section and index.
        let mut b = good.clone();
        let at = HEADER_LEN + 4 * 20; // 9 normalisation values, then encoder.w1[11]
        b[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        fix_crc(&mut b);
        assert_eq!(locate(&dims(), true, at), Some((Section::EncW1, 11)));
        assert_eq!(Model::from_bytes(&b), Err(ModelError::NonFinite { section: "encoder.w1", index: 11 }));
        // A zero scale.
        let mut b = good.clone();
        let at = HEADER_LEN + 4 * 5; // x_std[1]
        b[at..at + 4].copy_from_slice(&0f32.to_le_bytes());
        fix_crc(&mut b);
        assert_eq!(Model::from_bytes(&b), Err(ModelError::BadScale { section: "x_std", index: 1 }));
    }

    #[test]
    fn save_and_load_files() {
        let dir = std::env::temp_dir().join(format!("slk-core-fmt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let m = random_model(dims(), false, 5);
        let path = dir.join("m.slk");
        m.save(&path).unwrap();
        assert_eq!(Model::load(&path).unwrap(), m);
        assert!(matches!(Model::load(&dir.join("missing.slk")), Err(ModelError::Io { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
