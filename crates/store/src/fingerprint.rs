//! Cache keys: a blake3 fingerprint over the stage name, the stage's code version, its config
//! section in canonical form and the fingerprints of its inputs — never names or mtimes alone.

use serde::Serialize;

/// Canonical JSON of a config section: object keys sorted, no whitespace, shortest round-trip
/// floats. Two configs that deserialize equal give the same string.
pub fn canonical_json<T: Serialize>(config: &T) -> Result<String, serde_json::Error> {
    // `serde_json::Value` keeps objects in a BTreeMap, so keys come out sorted.
    let value = serde_json::to_value(config)?;
    serde_json::to_string(&value)
}

/// Hash of a canonical config string.
pub fn config_hash(canonical: &str) -> String {
    let mut h = blake3::Hasher::new();
    h.update(b"rightplace-config\0");
    h.update(canonical.as_bytes());
    h.finalize().to_hex().to_string()
}

/// Builds the fingerprint of one stage item. Inputs must be added in a deterministic order; the
/// runner sorts them.
pub struct FingerprintBuilder {
    hasher: blake3::Hasher,
}

impl FingerprintBuilder {
    pub fn new(stage: &str, code_version: u32, config_hash: &str, item: &str) -> Self {
        let mut hasher = blake3::Hasher::new();
        hasher.update(b"rightplace-item\0");
        for part in [stage.as_bytes(), &code_version.to_le_bytes(), config_hash.as_bytes(), item.as_bytes()] {
            hasher.update(&(part.len() as u64).to_le_bytes());
            hasher.update(part);
        }
        FingerprintBuilder { hasher }
    }

    /// An upstream item this item reads, with that item's fingerprint.
    pub fn input(&mut self, stage: &str, item: &str, fingerprint: &str) -> &mut Self {
        self.hasher.update(b"in\0");
        for part in [stage, item, fingerprint] {
            self.hasher.update(&(part.len() as u64).to_le_bytes());
            self.hasher.update(part.as_bytes());
        }
        self
    }

    /// Any other input, e.g. the content hash of a source file.
    pub fn extra(&mut self, label: &str, bytes: &[u8]) -> &mut Self {
        self.hasher.update(b"ex\0");
        self.hasher.update(&(label.len() as u64).to_le_bytes());
        self.hasher.update(label.as_bytes());
        self.hasher.update(&(bytes.len() as u64).to_le_bytes());
        self.hasher.update(bytes);
        self
    }

    pub fn finish(&self) -> String {
        self.hasher.finalize().to_hex().to_string()
    }
}

/// Keys whose values differ between two canonical configs, as dotted paths with old → new.
pub fn config_diff(old: &str, new: &str) -> Vec<String> {
    let (Ok(a), Ok(b)) = (serde_json::from_str(old), serde_json::from_str(new)) else {
        return vec!["(config not comparable)".to_string()];
    };
    let mut out = Vec::new();
    diff_values("", &a, &b, &mut out);
    out
}

fn diff_values(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => diff_values(&p, u, v, out),
                    (Some(u), None) => out.push(format!("{p}: {u} → (absent)")),
                    (None, Some(v)) => out.push(format!("{p}: (absent) → {v}")),
                    (None, None) => {}
                }
            }
        }
        _ if a != b => out.push(format!("{}: {a} → {b}", if path.is_empty() { "(root)" } else { path })),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Cfg {
        b: f64,
        a: u32,
    }

    #[test]
    fn canonical_sorts_keys_and_hash_changes_with_values() {
        let s = canonical_json(&Cfg { b: 0.5, a: 3 }).unwrap();
        assert_eq!(s, r#"{"a":3,"b":0.5}"#);
        assert_ne!(config_hash(&s), config_hash(&canonical_json(&Cfg { b: 0.25, a: 3 }).unwrap()));
    }

    #[test]
    fn fingerprint_depends_on_every_part() {
        let base = FingerprintBuilder::new("s", 1, "c", "i").finish();
        assert_ne!(base, FingerprintBuilder::new("s", 2, "c", "i").finish());
        assert_ne!(base, FingerprintBuilder::new("s", 1, "d", "i").finish());
        assert_ne!(base, FingerprintBuilder::new("s", 1, "c", "j").finish());
        assert_ne!(base, FingerprintBuilder::new("t", 1, "c", "i").finish());
        let mut b = FingerprintBuilder::new("s", 1, "c", "i");
        b.input("u", "x", "f");
        assert_ne!(base, b.finish());
        // Length prefixes keep ("ab","c") and ("a","bc") apart.
        assert_ne!(
            FingerprintBuilder::new("ab", 1, "c", "i").finish(),
            FingerprintBuilder::new("a", 1, "bc", "i").finish()
        );
    }

    #[test]
    fn diff_names_changed_keys() {
        let d = config_diff(r#"{"k":5,"n":{"x":1}}"#, r#"{"k":7,"n":{"x":1}}"#);
        assert_eq!(d, vec!["k: 5 → 7".to_string()]);
    }
}
