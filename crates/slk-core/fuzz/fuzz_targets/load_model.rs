//! Any bytes given to the `.slk` loader give a model or an error, never a panic; a loaded model
//! runs and writes back to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slk_core::Model;

fuzz_target!(|data: &[u8]| {
    if let Ok(model) = Model::from_bytes(data) {
        let dims = model.dims();
        let mut buf = [0u8; 20 + 4 * slk_core::layout::MAX_PARAMS + 4];
        let n = model.write_into(&mut buf[..model.encoded_len()]).expect("encoded length fits");
        assert_eq!(&buf[..n], data, "a loaded model writes back to its bytes");
        let x = [0.1f32; slk_core::layout::MAX_P];
        let mut z = [0f32; slk_core::layout::MAX_D];
        let mut xh = [0f32; slk_core::layout::MAX_P];
        let u = [0.5f32; slk_core::layout::MAX_Q];
        let _ = model.encode(&x[..dims.p], &mut z[..dims.d]);
        let zc = z;
        let _ = model.predict(&zc[..dims.d], &u[..dims.q], &mut z[..dims.d]);
        let _ = model.decode(&z[..dims.d], &mut xh[..dims.p]);
    }
});
