//! Regenerates `models/sensor_d2.slk`, the small model the sensor-node example embeds:
//!
//! `cargo run -p slk-core --example make_sensor_model`
//!
//! Seeded random weights (seed 2026), not a trained model: the example shows the embedded loop,
//! not prediction quality. The normalisation matches the reference cart-pole's typical spread.

use slk_core::{Dims, Model, ModelParts, Section};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dims = Dims { p: 4, q: 1, d: 2, h1: 32 };
    let random = slk_core::testing::random_model(dims, false, 2026);
    let s = |sec| random.section(sec);
    let parts = ModelParts {
        dims,
        x_mean: &[0.0; 4],
        x_std: &[0.6, 0.6, 0.05, 0.3],
        u_scale: &[10.0],
        enc_w1: s(Section::EncW1),
        enc_b1: s(Section::EncB1),
        enc_w2: s(Section::EncW2),
        enc_b2: s(Section::EncB2),
        dec_w1: s(Section::DecW1),
        dec_b1: s(Section::DecB1),
        dec_w2: s(Section::DecW2),
        dec_b2: s(Section::DecB2),
        d_a: s(Section::DA),
        d_b: s(Section::DB),
        lsk: None,
    };
    let model = Model::from_parts(&parts)?;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/sensor_d2.slk");
    model.save(&path)?;
    println!("wrote {} ({} bytes)", path.display(), model.encoded_len());
    Ok(())
}
