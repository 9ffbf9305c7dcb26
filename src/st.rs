//! A deterministic safetensors writer.
//!
//! `safetensors::serialize` takes its metadata as a `HashMap`, whose iteration
//! order is random per process, so the same model written twice gave different
//! bytes. Here the header is a JSON object with sorted keys (serde_json's default
//! map) and the data follow in the order given, so equal inputs give equal bytes.
//! Reading stays with the `safetensors` crate.

use std::collections::BTreeMap;

/// One tensor to write: name, safetensors dtype ("F32", "F64", "I64", ...), shape
/// and its little-endian bytes.
pub struct Entry<'a> {
    pub name: &'a str,
    pub dtype: &'a str,
    pub shape: Vec<usize>,
    pub bytes: &'a [u8],
}

/// Serialises `entries` and `metadata` as a safetensors file.
pub fn serialize(entries: &[Entry<'_>], metadata: &BTreeMap<String, String>) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    if !metadata.is_empty() {
        let md: serde_json::Map<String, serde_json::Value> = metadata
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
            .collect();
        header.insert("__metadata__".into(), serde_json::Value::Object(md));
    }
    let mut at = 0usize;
    for e in entries {
        let end = at + e.bytes.len();
        header.insert(
            e.name.to_string(),
            serde_json::json!({ "dtype": e.dtype, "shape": e.shape, "data_offsets": [at, end] }),
        );
        at = end;
    }
    let mut head = serde_json::Value::Object(header).to_string().into_bytes();
    // safetensors pads the header with spaces to a multiple of 8 bytes.
    while !head.len().is_multiple_of(8) {
        head.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + head.len() + at);
    out.extend((head.len() as u64).to_le_bytes());
    out.extend(head);
    for e in entries {
        out.extend_from_slice(e.bytes);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::SafeTensors;

    #[test]
    fn readable_by_the_crate_and_byte_stable() {
        let a: Vec<u8> = [1.5f32, -2.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let b: Vec<u8> = 7i64.to_le_bytes().to_vec();
        let mut md = BTreeMap::new();
        for k in ["zeta", "alpha", "mid"] {
            md.insert(k.to_string(), format!("value of {k}"));
        }
        let entries = [
            Entry {
                name: "w",
                dtype: "F32",
                shape: vec![2],
                bytes: &a,
            },
            Entry {
                name: "n",
                dtype: "I64",
                shape: vec![],
                bytes: &b,
            },
        ];
        let bytes = serialize(&entries, &md);
        assert_eq!(bytes, serialize(&entries, &md));
        let st = SafeTensors::deserialize(&bytes).unwrap();
        assert_eq!(st.tensor("w").unwrap().data(), &a[..]);
        assert_eq!(st.tensor("n").unwrap().shape(), &[] as &[usize]);
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        assert_eq!(meta.metadata().as_ref().unwrap()["mid"], "value of mid");
    }
}
