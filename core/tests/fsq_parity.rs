//! FSQ parity with the Python reference (vector-quantize-pytorch's `FSQ`): indices and
//! normalised codes must match bit for bit on the committed vectors, which
//! `scripts/fsq/make_vectors.py` generated (random, linear-range and near-boundary latents).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use plan8_core::Fsq;

#[derive(serde::Deserialize)]
struct Vectors {
    reference: String,
    levels: Vec<u8>,
    count: usize,
    latent_bits: Vec<Vec<u32>>,
    indices: Vec<u16>,
    code_bits: Vec<Vec<u32>>,
}

fn load() -> Vectors {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/fsq_vectors.json"
    ))
    .expect("committed parity vectors");
    serde_json::from_str(&text).expect("valid parity vector JSON")
}

#[test]
fn indices_and_codes_match_the_python_reference_bit_for_bit() {
    let v = load();
    assert!(
        v.count >= 10_000,
        "need at least 10,000 vectors, found {}",
        v.count
    );
    assert_eq!(v.latent_bits.len(), v.count);
    let fsq = Fsq::new(&v.levels).unwrap();
    let mut mismatches = Vec::new();
    for i in 0..v.count {
        let z: Vec<f32> = v.latent_bits[i]
            .iter()
            .map(|&b| f32::from_bits(b))
            .collect();
        let index = fsq.quantize(&z).unwrap();
        let mut code = [0.0f32; 6];
        fsq.code(index, &mut code).unwrap();
        let mut direct = [0.0f32; 6];
        fsq.quantize_to_code(&z, &mut direct).unwrap();
        let want: Vec<u32> = v.code_bits[i].clone();
        let got: Vec<u32> = code.iter().map(|c| c.to_bits()).collect();
        let got_direct: Vec<u32> = direct.iter().map(|c| c.to_bits()).collect();
        if index != v.indices[i] || got != want || got_direct != want {
            mismatches.push((i, index, v.indices[i]));
        }
    }
    assert!(
        mismatches.is_empty(),
        "{} of {} vectors differ from {} (first: {:?})",
        mismatches.len(),
        v.count,
        v.reference,
        &mismatches[..mismatches.len().min(5)]
    );
}

#[test]
fn batch_quantize_agrees_with_single_quantize_on_the_reference_vectors() {
    let v = load();
    let fsq = Fsq::new(&v.levels).unwrap();
    let flat: Vec<f32> = v
        .latent_bits
        .iter()
        .flatten()
        .map(|&b| f32::from_bits(b))
        .collect();
    let mut out = vec![0u16; v.count];
    fsq.quantize_batch(&flat, &mut out).unwrap();
    assert_eq!(out, v.indices);
    let mut codes = vec![0.0f32; v.count * 6];
    fsq.code_batch(&out, &mut codes).unwrap();
    let want: Vec<u32> = v.code_bits.iter().flatten().copied().collect();
    assert_eq!(codes.iter().map(|c| c.to_bits()).collect::<Vec<_>>(), want);
}
