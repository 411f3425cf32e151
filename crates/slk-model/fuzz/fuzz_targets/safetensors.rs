//! Any bytes given to the safetensors importer give a model or an error, never a panic; an
//! imported model exports to safetensors that import to the same model, and it runs: encode,
//! predict and decode either succeed or return an error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slk_model::{from_safetensors, to_safetensors};

fuzz_target!(|data: &[u8]| {
    if let Ok(model) = from_safetensors(data) {
        let again = from_safetensors(&to_safetensors(&model).expect("an imported model exports"))
            .expect("an exported model imports");
        assert_eq!(again.to_bytes(), model.to_bytes(), "export and import keep every bit");
        let dims = model.dims();
        let x = vec![0.1f32; dims.p];
        let u = vec![0.5f32; dims.q];
        let mut z = vec![0f32; dims.d];
        let mut z1 = vec![0f32; dims.d];
        let mut xh = vec![0f32; dims.p];
        if model.encode(&x, &mut z).is_ok() && model.predict(&z, &u, &mut z1).is_ok() {
            let _ = model.decode(&z1, &mut xh);
        }
    }
});
