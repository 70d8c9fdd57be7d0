//! The shipped `pipeline.toml` parses, spells out every field, and bad files give one-line errors
//! naming file, line and key.

use super::*;

const SHIPPED: &str = include_str!("../../../pipeline.toml");

fn shipped() -> PipelineConfig {
    PipelineConfig::parse(SHIPPED, Path::new("pipeline.toml")).unwrap()
}

/// Dotted paths of every leaf of a TOML value.
fn leaves(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                leaves(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, x, out);
            }
        }
        _ => out.push(prefix.to_string()),
    }
}

#[test]
fn shipped_file_parses_and_names_every_field() {
    let cfg = shipped();
    assert!(cfg.synth.contains_key("tiny") && cfg.synth.contains_key("demo") && cfg.synth.contains_key("inloc"));
    // Every field the structs serialise must be written in the file: nothing hides in a default.
    let written: toml::Value = toml::from_str(SHIPPED).unwrap();
    let full = toml::Value::try_from(&cfg).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    leaves("", &written, &mut a);
    leaves("", &full, &mut b);
    a.sort();
    b.sort();
    let missing: Vec<&String> = b.iter().filter(|k| !a.contains(k)).collect();
    assert!(missing.is_empty(), "pipeline.toml does not spell out: {missing:?}");
}

#[test]
fn synth_presets_match_the_generator_crate() {
    let cfg = shipped();
    for name in ["tiny", "demo", "inloc"] {
        assert_eq!(
            cfg.synth[name],
            SynthConfig::preset(name).unwrap(),
            "preset {name} differs from crates/synth/presets.toml"
        );
    }
}

#[test]
fn unknown_key_names_file_line_and_key() {
    let text = SHIPPED.replacen("[normals]\n", "[normals]\nwindw_size = 5\n", 1);
    let e = PipelineConfig::parse(&text, Path::new("my/pipeline.toml")).unwrap_err();
    let msg = e.to_string();
    let line = text.lines().position(|l| l.starts_with("windw_size")).unwrap() + 1;
    assert!(msg.starts_with(&format!("my/pipeline.toml:{line}:")), "{msg}");
    assert!(msg.contains("[normals]") && msg.contains("windw_size"), "{msg}");
    assert!(!msg.contains('\n'), "one line: {msg}");
}

#[test]
fn wrong_type_names_the_key() {
    let text = SHIPPED.replacen("threads = 0", "threads = \"many\"", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.starts_with("p.toml:") && msg.contains("[run]") && msg.contains("threads"), "{msg}");
}

#[test]
fn missing_file_and_bad_preset() {
    let e = PipelineConfig::load(Path::new("/nonexistent/pipeline.toml")).unwrap_err();
    assert!(e.to_string().starts_with("/nonexistent/pipeline.toml: cannot read"), "{e}");
    let text = SHIPPED.replacen("preset = \"demo\"", "preset = \"huge\"", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.contains("names no [synth.huge]"), "{msg}");
    let msg = PipelineConfig::parse("this is not toml", Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.starts_with("p.toml:1:"), "{msg}");
}

/// Line (1-based) of the first line starting with `prefix`.
fn line_of(text: &str, prefix: &str) -> usize {
    text.lines().position(|l| l.starts_with(prefix)).unwrap() + 1
}

#[test]
fn non_finite_floats_are_refused_at_their_value() {
    for (key, v) in [
        ("pnv_weight_without_normals", "nan"),
        ("min_descriptor_distance", "inf"),
        ("random_max_translation_m", "-inf"),
        ("random_max_rotation_deg", "+inf"),
        ("curve_max_rotation_deg", "-nan"),
        ("curve_max_distance_m", "inf"),
        ("max_planarity_ratio", "nan"),
        ("learning_rate", "inf"),
    ] {
        let old = SHIPPED.lines().find(|l| l.starts_with(&format!("{key} = "))).unwrap();
        let text = SHIPPED.replacen(old, &format!("{key} = {v}"), 1);
        let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
        let line = line_of(&text, &format!("{key} = "));
        let col = key.len() + 4;
        assert!(msg.starts_with(&format!("p.toml:{line}:{col}: [")), "{msg}");
        assert!(msg.contains(key) && msg.contains("not a finite number"), "{msg}");
        assert!(!msg.contains('\n'), "{msg}");
    }
    // Also inside arrays (thresholds) and presets.
    let text = SHIPPED.replacen("[0.25, 5.0]", "[0.25, nan]", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.contains("[eval] thresholds") && msg.contains("finite"), "{msg}");
}

#[test]
fn range_errors_name_line_column_and_the_section_once() {
    let text = SHIPPED.replacen("window_size = 5\n", "window_size = 4\n", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    let line = line_of(&text, "window_size = 4");
    assert_eq!(msg, format!("p.toml:{line}:15: [normals] window_size: must be odd and at least 3"));
    let text = SHIPPED.replacen("window_size = 5\n", "window_size = 1001\n", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("p.toml:{line}:15: [normals] window_size: must be at most")), "{msg}");
    let text = SHIPPED.replacen("epochs = 10", "epochs = 0", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("p.toml:{}:10: [trainpv.train] epochs:", line_of(&text, "epochs"))), "{msg}");
    let text = SHIPPED.replacen("\"DensePNV@graph\"]", "\"DensePNV@grpah\"]", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.starts_with(&format!("p.toml:{}:", line_of(&text, "oracle = "))), "{msg}");
    assert!(msg.contains("[eval] oracle: \"DensePNV@grpah\" is not a method"), "{msg}");
    let text = SHIPPED.replacen("submission_method = \"DensePV+S@graph\"", "submission_method = \"X\"", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.contains("[eval] submission_method: \"X\""), "{msg}");
}

#[test]
fn an_unknown_table_is_blamed_on_itself() {
    let text = SHIPPED.replacen("[eval]\n", "[evaluation]\nx = 1\n\n[eval]\n", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    let line = line_of(&text, "[evaluation]");
    assert!(msg.starts_with(&format!("p.toml:{line}:")), "{msg}");
    assert!(msg.contains("evaluation") && !msg.contains("[trainpv"), "{msg}");
}

#[test]
fn a_config_needing_a_left_out_runtime_is_refused_with_the_build_command() {
    let none = BuildFeatures { onnx: false, candle_reference: false };
    let all = BuildFeatures { onnx: true, candle_reference: true };
    // The shipped config needs neither.
    let cfg = shipped();
    assert_eq!(cfg.check_build(none), Ok(()));
    // [predict] naming a model needs the ONNX runtime; a disabled stage does not.
    let mut p = shipped();
    p.predict.enabled = true;
    p.predict.segmentation.model = "models/seg.onnx".into();
    let e = p.check_build(none).unwrap_err();
    assert!(e.contains("[predict]") && e.contains("--features onnx"), "{e}");
    assert!(!e.contains('\n'), "one line: {e}");
    assert_eq!(p.check_build(BuildFeatures { onnx: true, candle_reference: false }), Ok(()));
    p.predict.enabled = false;
    assert_eq!(p.check_build(none), Ok(()));
    // backend = "candle" needs the candle reference, while TrainPV is enabled.
    let mut t = shipped();
    t.trainpv.train.backend = rp_trainpv::Backend::Candle;
    let e = t.check_build(none).unwrap_err();
    assert!(e.contains("[trainpv.train]") && e.contains("--features candle-reference"), "{e}");
    assert_eq!(t.check_build(all), Ok(()));
    t.trainpv.enabled = false;
    assert_eq!(t.check_build(none), Ok(()));
    // This build's own features are what the binaries check.
    assert_eq!(BuildFeatures::THIS_BUILD.onnx, rp_predict::ONNX_RUNTIME);
    assert_eq!(BuildFeatures::THIS_BUILD.candle_reference, rp_trainpv::CANDLE_REFERENCE);
}

#[test]
fn scan_points_parse_and_default_to_compact() {
    let cfg = PipelineConfig::parse(SHIPPED, Path::new("p.toml")).unwrap();
    assert_eq!(cfg.run.scan_points, crate::ScanPoints::Compact);
    let text = SHIPPED.replacen("scan_points = \"compact\"", "scan_points = \"xyz\"", 1);
    assert_eq!(PipelineConfig::parse(&text, Path::new("p.toml")).unwrap().run.scan_points, crate::ScanPoints::Xyz);
    let text = SHIPPED.replacen("scan_points = \"compact\"\n", "", 1);
    assert_eq!(PipelineConfig::parse(&text, Path::new("p.toml")).unwrap().run.scan_points, crate::ScanPoints::Compact);
    let text = SHIPPED.replacen("scan_points = \"compact\"", "scan_points = \"ranges\"", 1);
    let msg = PipelineConfig::parse(&text, Path::new("p.toml")).unwrap_err().to_string();
    assert!(msg.starts_with("p.toml:") && msg.contains("scan_points"), "{msg}");
}
