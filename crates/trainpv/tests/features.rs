//! Feature extractors and similarity maps: shapes, values and error messages (the ResNet-18
//! extractor's are in resnet.rs).

use rp_trainpv::{DenseGrid, FeatureExtractor, PrecomputedDescriptors, cosine_similarity_map};

#[test]
fn precomputed_extractor_is_a_validating_identity() {
    let ex = PrecomputedDescriptors { channels: Some(128) };
    let g = DenseGrid::new(128, 2, 3, (0..768).map(|i| i as f32).collect()).unwrap();
    assert_eq!(ex.extract(&g).unwrap(), g);
    let g4 = DenseGrid::new(4, 2, 3, vec![1.0; 24]).unwrap();
    assert!(ex.extract(&g4).is_err());
    assert!(DenseGrid::new(4, 2, 3, vec![1.0; 23]).is_err());
    let nan = DenseGrid { data: vec![f32::NAN; 24], ..g4 };
    assert!(PrecomputedDescriptors::default().extract(&nan).is_err());
}

#[test]
fn cosine_similarity_values() {
    // 2 channels, 1×4 grid: identical, orthogonal, opposite, zero descriptor.
    let photo = [1.0, 1.0, 1.0, 0.0, /* ch1 */ 2.0, 0.0, 2.0, 0.0];
    let render = [3.0, 0.0, -1.0, 5.0, /* ch1 */ 6.0, 1.0, -2.0, 5.0];
    let s = cosine_similarity_map(&photo, &render, 2, 1, 4).unwrap();
    assert!((s[0] - 1.0).abs() < 1e-6);
    assert!(s[1].abs() < 1e-6);
    assert!((s[2] + 1.0).abs() < 1e-6);
    assert_eq!(s[3], 0.0);
    assert!(cosine_similarity_map(&photo, &render[..7], 2, 1, 4).is_err());
    assert!(cosine_similarity_map(&photo, &render, 2, 2, 4).is_err());
    assert!(cosine_similarity_map(&[], &[], 0, 1, 4).is_err());
}
