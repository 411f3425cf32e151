//! As `load_model`, but the input's last four bytes are replaced by the CRC of the rest, so
//! the fuzzer gets past the checksum and exercises the dimension, capacity and value checks.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slk_core::Model;

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 || data.len() > 64 * 1024 {
        return;
    }
    let mut bytes = data.to_vec();
    let n = bytes.len();
    let crc = slk_core::crc::crc32(&bytes[..n - 4]);
    bytes[n - 4..].copy_from_slice(&crc.to_le_bytes());
    if let Ok(model) = Model::from_bytes(&bytes) {
        assert_eq!(model.to_bytes(), bytes, "a loaded model writes back to its bytes");
        let d = model.dims();
        let mut z = vec![0f32; d.d];
        let _ = model.encode(&vec![0.25f32; d.p], &mut z);
    }
});
