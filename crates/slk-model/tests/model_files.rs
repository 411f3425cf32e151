//! Property tests of the two model-file readers on damaged files: the committed `.slk` model
//! and its safetensors export with bytes flipped, cut, inserted or appended. Every damaged file
//! is a model or an error, never a panic; a model read back writes to a file that reads back to
//! the same bits, and it runs (encode, predict and decode succeed or return an error). The
//! seed is fixed, so a run is reproducible.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use slk_core::Model;
use slk_model::{from_safetensors, to_safetensors};

const SLK: &[u8] = include_bytes!("../../slk-core/models/sensor_d2.slk");

fn runner(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(20261225), ..Config::default() }
}

/// One damage to a file: flip a byte, cut the tail, insert bytes, append bytes.
#[derive(Debug, Clone)]
enum Damage {
    Flip(prop::sample::Index, u8),
    Cut(prop::sample::Index),
    Insert(prop::sample::Index, Vec<u8>),
    Append(Vec<u8>),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        4 => (any::<prop::sample::Index>(), 1u8..=255).prop_map(|(i, x)| Damage::Flip(i, x)),
        1 => any::<prop::sample::Index>().prop_map(Damage::Cut),
        1 => (any::<prop::sample::Index>(), proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(i, v)| Damage::Insert(i, v)),
        1 => proptest::collection::vec(any::<u8>(), 1..16).prop_map(Damage::Append),
    ]
}

fn apply(bytes: &[u8], damages: &[Damage]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for d in damages {
        match d {
            Damage::Flip(i, x) if !b.is_empty() => {
                let k = i.index(b.len());
                b[k] ^= x;
            }
            Damage::Cut(i) => b.truncate(i.index(b.len() + 1)),
            Damage::Insert(i, v) => {
                let k = i.index(b.len() + 1);
                b.splice(k..k, v.iter().copied());
            }
            Damage::Append(v) => b.extend_from_slice(v),
            Damage::Flip(..) => {}
        }
    }
    b
}

fn runs(model: &Model) {
    let dims = model.dims();
    let (x, u) = (vec![0.1f32; dims.p], vec![0.5f32; dims.q]);
    let (mut z, mut z1, mut xh) = (vec![0f32; dims.d], vec![0f32; dims.d], vec![0f32; dims.p]);
    if model.encode(&x, &mut z).is_ok() && model.predict(&z, &u, &mut z1).is_ok() {
        let _ = model.decode(&z1, &mut xh);
    }
}

proptest! {
    #![proptest_config(runner(5000))]

    #[test]
    fn a_damaged_slk_file_is_a_model_or_an_error(damages in proptest::collection::vec(damage(), 1..4)) {
        let bytes = apply(SLK, &damages);
        if let Ok(m) = Model::from_bytes(&bytes) {
            prop_assert_eq!(m.to_bytes(), bytes.clone());
            runs(&m);
        }
    }

    #[test]
    fn a_damaged_safetensors_file_is_a_model_or_an_error(damages in proptest::collection::vec(damage(), 1..4)) {
        let clean = to_safetensors(&Model::from_bytes(SLK).unwrap()).unwrap();
        let bytes = apply(&clean, &damages);
        if let Ok(m) = from_safetensors(&bytes) {
            let again = from_safetensors(&to_safetensors(&m).unwrap()).unwrap();
            prop_assert_eq!(again.to_bytes(), m.to_bytes());
            runs(&m);
        }
    }
}
