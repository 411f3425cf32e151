//! A deployable model as safetensors, for PyTorch or JAX users, and back, bit for bit.
//!
//! Tensors (little-endian f32, shapes as written; weights input-major, so a PyTorch
//! `nn.Linear` takes `weight = W.T`):
//!
//! | name | shape | what |
//! |---|---|---|
//! | `norm.x_mean`, `norm.x_std` | [p] | `x_n = (x − x_mean) / x_std` |
//! | `norm.u_scale` | [q] | `u_n = u / u_scale` |
//! | `encoder.w1`, `encoder.b1` | [p, h1], [h1] | `h = relu(x_n W1 + b1)` |
//! | `encoder.w2`, `encoder.b2` | [h1, d], [d] | `z = sigmoid(h W2 + b2)` |
//! | `decoder.w1`, `decoder.b1` | [d, h1], [h1] | `h = relu(z W1 + b1)` |
//! | `decoder.w2`, `decoder.b2` | [h1, p], [p] | `x = (h W2 + b2) x_std + x_mean` |
//! | `koopman.d_a`, `koopman.d_b` | [d, d], [d, q] | `z' = K_A z + K_B u_n` with `K_A = L_A D_A`, `K_B = L_B D_B` |
//! | `lsk.l_a`, `lsk.l_b` | [d, d] | the adapters (only in a phase-2 model; identity otherwise) |
//! | `plant.a`, `plant.b`, `plant.k` | [p, p], [p, q], [q, p] | the decoded controllers' full-state model `x' = A x + B u` and LQR gain (only with the plant block) |
//!
//! The metadata carries `format = "slk"`, the `.slk` format version and p, q, d, h1.

use std::collections::HashMap;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use slk_core::Model;
use slk_core::layout::Section;

use crate::error::{Error, Result};

/// (tensor name, section, shape from (p, q, d, h1)).
type Entry = (&'static str, Section, fn(usize, usize, usize, usize) -> Vec<usize>);

const ENTRIES: [Entry; 18] = [
    ("norm.x_mean", Section::XMean, |p, _, _, _| vec![p]),
    ("norm.x_std", Section::XStd, |p, _, _, _| vec![p]),
    ("norm.u_scale", Section::UScale, |_, q, _, _| vec![q]),
    ("encoder.w1", Section::EncW1, |p, _, _, h| vec![p, h]),
    ("encoder.b1", Section::EncB1, |_, _, _, h| vec![h]),
    ("encoder.w2", Section::EncW2, |_, _, d, h| vec![h, d]),
    ("encoder.b2", Section::EncB2, |_, _, d, _| vec![d]),
    ("decoder.w1", Section::DecW1, |_, _, d, h| vec![d, h]),
    ("decoder.b1", Section::DecB1, |_, _, _, h| vec![h]),
    ("decoder.w2", Section::DecW2, |p, _, _, h| vec![h, p]),
    ("decoder.b2", Section::DecB2, |p, _, _, _| vec![p]),
    ("koopman.d_a", Section::DA, |_, _, d, _| vec![d, d]),
    ("koopman.d_b", Section::DB, |_, q, d, _| vec![d, q]),
    ("lsk.l_a", Section::LA, |_, _, d, _| vec![d, d]),
    ("lsk.l_b", Section::LB, |_, _, d, _| vec![d, d]),
    ("plant.a", Section::PlantA, |p, _, _, _| vec![p, p]),
    ("plant.b", Section::PlantB, |p, q, _, _| vec![p, q]),
    ("plant.k", Section::PlantK, |p, q, _, _| vec![q, p]),
];

fn st_err(what: &str) -> impl Fn(safetensors::SafeTensorError) -> Error + '_ {
    move |e| Error::Data(format!("safetensors {what}: {e}"))
}

/// The model as safetensors bytes.
pub fn to_safetensors(model: &Model) -> Result<Vec<u8>> {
    let dm = model.dims();
    let (p, q, d, h) = (dm.p, dm.q, dm.d, dm.h1);
    let bytes: Vec<(&str, Vec<usize>, Vec<u8>)> = ENTRIES
        .iter()
        .filter(|(_, s, _)| s.present(model.has_lsk(), model.has_plant()))
        .map(|&(name, s, shape)| {
            (name, shape(p, q, d, h), model.section(s).iter().flat_map(|v| v.to_le_bytes()).collect())
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(name, shape, data)| {
            Ok((name.to_string(), TensorView::new(Dtype::F32, shape.clone(), data).map_err(st_err(name))?))
        })
        .collect::<Result<Vec<_>>>()?;
    let meta: HashMap<String, String> = [
        ("format", "slk".to_string()),
        ("slk_format_version", if model.has_plant() { slk_core::format::VERSION } else { 1 }.to_string()),
        ("p", p.to_string()),
        ("q", q.to_string()),
        ("d", d.to_string()),
        ("h1", h.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    safetensors::serialize(views, &Some(meta)).map_err(st_err("write"))
}

/// The header metadata [`to_safetensors`] writes, where a file has it, against the tensors:
/// `format` is `slk`, each of `p`, `q`, `d`, `h1` given is the tensors' dimension, and
/// `slk_format_version` is one this build reads (2 exactly when the plant block is there).
fn check_metadata(meta: &HashMap<String, String>, dims: [(&str, usize); 4], plant: bool) -> Result<()> {
    let bad = |what: String| Err(Error::Data(format!("safetensors metadata: {what}")));
    if let Some(f) = meta.get("format")
        && f != "slk"
    {
        return bad(format!("`format` = {f:?}, expected \"slk\""));
    }
    for (key, got) in dims {
        if let Some(v) = meta.get(key)
            && v.parse::<usize>().ok() != Some(got)
        {
            return bad(format!("`{key}` = {v:?}, but the tensors have {key} = {got}"));
        }
    }
    if let Some(v) = meta.get("slk_format_version") {
        let want = if plant { slk_core::format::VERSION } else { 1 };
        match v.parse::<u32>() {
            Ok(n) if n == u32::from(want) => {}
            _ => {
                return bad(format!(
                    "`slk_format_version` = {v:?}, expected {want} ({} plant block)",
                    if plant { "with a" } else { "no" }
                ));
            }
        }
    }
    Ok(())
}

/// A model from safetensors bytes written by [`to_safetensors`] (or by hand with the same names,
/// shapes and dtype); a missing tensor, a wrong shape or dtype is an error naming it.
pub fn from_safetensors(bytes: &[u8]) -> Result<Model> {
    let st = SafeTensors::deserialize(bytes).map_err(st_err("read"))?;
    let get = |name: &str| -> Result<Option<(Vec<usize>, Vec<f32>)>> {
        match st.tensor(name) {
            Ok(t) => {
                if t.dtype() != Dtype::F32 {
                    return Err(Error::Data(format!(
                        "safetensors `{name}`: dtype {:?}, expected F32",
                        t.dtype()
                    )));
                }
                let v =
                    t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
                Ok(Some((t.shape().to_vec(), v)))
            }
            Err(safetensors::SafeTensorError::TensorNotFound(_)) => Ok(None),
            Err(e) => Err(st_err(name)(e)),
        }
    };
    let need = |name: &str| {
        get(name)?.ok_or_else(|| Error::Data(format!("safetensors: tensor `{name}` is missing")))
    };
    // Dimensions from the shapes: encoder.w1 is [p, h1], encoder.w2 [h1, d], norm.u_scale [q].
    let (w1_shape, _) = need("encoder.w1")?;
    let (w2_shape, _) = need("encoder.w2")?;
    let (u_shape, _) = need("norm.u_scale")?;
    let (&[p, h], &[_, d], &[q]) = (w1_shape.as_slice(), w2_shape.as_slice(), u_shape.as_slice()) else {
        return Err(Error::Data(
            "safetensors: encoder.w1, encoder.w2 or norm.u_scale has the wrong rank".into(),
        ));
    };
    let mut values: HashMap<&str, Vec<f32>> = HashMap::new();
    let lsk = get("lsk.l_a")?.is_some();
    let plant = get("plant.a")?.is_some();
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(st_err("read"))?;
    if let Some(meta) = header.metadata() {
        check_metadata(meta, [("p", p), ("q", q), ("d", d), ("h1", h)], plant)?;
    }
    for &(name, s, shape) in &ENTRIES {
        if !s.present(lsk, plant) {
            continue;
        }
        let (got, v) = need(name)?;
        let want = shape(p, q, d, h);
        if got != want {
            return Err(Error::Data(format!("safetensors `{name}`: shape {got:?}, expected {want:?}")));
        }
        values.insert(name, v);
    }
    let v = |n: &str| values[n].as_slice();
    let model = Model::from_parts(&slk_core::ModelParts {
        dims: slk_core::Dims { p, q, d, h1: h },
        x_mean: v("norm.x_mean"),
        x_std: v("norm.x_std"),
        u_scale: v("norm.u_scale"),
        enc_w1: v("encoder.w1"),
        enc_b1: v("encoder.b1"),
        enc_w2: v("encoder.w2"),
        enc_b2: v("encoder.b2"),
        dec_w1: v("decoder.w1"),
        dec_b1: v("decoder.b1"),
        dec_w2: v("decoder.w2"),
        dec_b2: v("decoder.b2"),
        d_a: v("koopman.d_a"),
        d_b: v("koopman.d_b"),
        lsk: lsk.then(|| (v("lsk.l_a"), v("lsk.l_b"))),
    })?;
    Ok(if plant { model.with_plant(v("plant.a"), v("plant.b"), v("plant.k"))? } else { model })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slk_to_safetensors_and_back_is_the_same_bytes_and_damage_is_named() {
        let slk = include_bytes!("../../slk-core/models/sensor_d2.slk");
        let m = Model::from_bytes(slk).unwrap();
        let st = to_safetensors(&m).unwrap();
        assert_eq!(from_safetensors(&st).unwrap().to_bytes(), slk.to_vec());
        let e = from_safetensors(&st[..st.len() / 2]).unwrap_err().to_string();
        assert!(e.contains("safetensors"), "{e}");
        // A phase-2 model with its adapters.
        use rand::SeedableRng;
        let dims = crate::NetDims { p: 4, q: 1, d: 3, h1: 8 };
        let (mut store, ids) = crate::NetIds::init(dims, &mut rand_chacha::ChaCha8Rng::seed_from_u64(2));
        let lsk = crate::LskIds::add_identity(&mut store, 3);
        store.get_mut(lsk.qa).value[1] = 0.25;
        let norm = crate::Normaliser { x_mean: vec![0.1; 4], x_std: vec![2.0; 4], u_scale: vec![3.0] };
        let m = crate::to_core_model_with(&store, &ids, Some(&lsk), dims, &norm).unwrap();
        let back = from_safetensors(&to_safetensors(&m).unwrap()).unwrap();
        assert!(back.has_lsk());
        assert_eq!(back.to_bytes(), m.to_bytes());
        // With the decoded controllers' plant block.
        let a: Vec<f32> = (0..16).map(|i| i as f32 * 0.01).collect();
        let with = m.with_plant(&a, &[0.0, 0.1, 0.0, 0.2], &[1.0, 2.0, 30.0, 4.0]).unwrap();
        let back = from_safetensors(&to_safetensors(&with).unwrap()).unwrap();
        assert!(back.has_plant() && back.has_lsk());
        assert_eq!(back.to_bytes(), with.to_bytes());
    }

    /// `bytes` written again with the metadata entry `key` set to `value`.
    fn with_meta(bytes: &[u8], key: &str, value: &str) -> Vec<u8> {
        let st = SafeTensors::deserialize(bytes).unwrap();
        let (_, header) = SafeTensors::read_metadata(bytes).unwrap();
        let mut meta = header.metadata().clone().unwrap();
        meta.insert(key.into(), value.into());
        let views: Vec<(String, TensorView<'_>)> = st
            .tensors()
            .into_iter()
            .map(|(n, t)| (n, TensorView::new(t.dtype(), t.shape().to_vec(), t.data()).unwrap()))
            .collect();
        safetensors::serialize(views, &Some(meta)).unwrap()
    }

    #[test]
    fn metadata_that_contradicts_the_tensors_is_an_error_naming_it() {
        let m = Model::from_bytes(include_bytes!("../../slk-core/models/sensor_d2.slk")).unwrap();
        let st = to_safetensors(&m).unwrap();
        assert!(from_safetensors(&with_meta(&st, "d", "2")).is_ok(), "agreeing metadata reads");
        for (key, value, want) in [
            ("d", "4", "`d` = \"4\", but the tensors have d = 2"),
            ("p", "x", "`p` = \"x\""),
            ("format", "other", "`format`"),
            ("slk_format_version", "7", "`slk_format_version` = \"7\""),
            ("slk_format_version", "2", "expected 1 (no plant block)"),
        ] {
            let e = from_safetensors(&with_meta(&st, key, value)).unwrap_err().to_string();
            assert!(e.contains(want), "{key} = {value}: {e}");
        }
    }
}
