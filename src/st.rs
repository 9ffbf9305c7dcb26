//! The safetensors container, read and written in one place: data sets
//! (`data::store`), model files (`nn::weights`) and checkpoints
//! (`train::checkpoint`) all go through here.
//!
//! Writing: `safetensors::serialize` takes its metadata as a `HashMap`, whose
//! iteration order is random per process, so the same model written twice would
//! give different bytes. Here the header is a JSON object with sorted keys
//! (serde_json's default map) and the data follow in the order given, so equal
//! inputs give equal bytes. [`header`] makes the header alone, for a writer that
//! streams the tensor data itself (a data set is too large to copy).
//!
//! Reading: [`parse`] checks a whole file in memory with the `safetensors`
//! crate; [`read_header`] reads and checks only the header from any
//! `Read + Seek` (a file), with the crate's checks and errors, so a reader can
//! then fetch parts of the data with [`read_at`] and never hold the whole file.
//!
//! Dtypes in use: "F32" (model tensors, checkpoints), "F64" (data-set signals),
//! "I64" (counters and row offsets).
// Writing serves the full build (data sets, model files from training); the
// inference-only build reads.
#![cfg_attr(not(feature = "full"), allow(dead_code))]

use std::collections::BTreeMap;
use std::io::{self, Read, Seek, SeekFrom};

pub use safetensors::tensor::{Dtype, Metadata, SafeTensorError, SafeTensors, TensorInfo};

/// One tensor to write: name, safetensors dtype ("F32", "F64", "I64", ...), shape
/// and its little-endian bytes.
pub(crate) struct Entry<'a> {
    pub name: &'a str,
    pub dtype: &'a str,
    pub shape: Vec<usize>,
    pub bytes: &'a [u8],
}

/// One tensor's place in a header: name, dtype, shape and its length in bytes.
pub(crate) struct Slot<'a> {
    pub name: &'a str,
    pub dtype: &'a str,
    pub shape: Vec<usize>,
    pub len: usize,
}

/// The header of a file holding `tensors` in this order (their data back to
/// back from offset 0) and `metadata`: the 8-byte little-endian length, the
/// JSON, and the spaces that pad it to a multiple of 8 bytes. The tensor data
/// follow it in the file.
pub fn header<'a>(
    tensors: impl IntoIterator<Item = Slot<'a>>,
    metadata: &BTreeMap<String, String>,
) -> Vec<u8> {
    let mut json = serde_json::Map::new();
    if !metadata.is_empty() {
        let md: serde_json::Map<String, serde_json::Value> = metadata
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone())))
            .collect();
        json.insert("__metadata__".into(), serde_json::Value::Object(md));
    }
    let mut at = 0usize;
    for t in tensors {
        let end = at + t.len;
        json.insert(
            t.name.to_string(),
            serde_json::json!({ "dtype": t.dtype, "shape": t.shape, "data_offsets": [at, end] }),
        );
        at = end;
    }
    let mut head = serde_json::Value::Object(json).to_string().into_bytes();
    // safetensors pads the header with spaces to a multiple of 8 bytes.
    while !head.len().is_multiple_of(8) {
        head.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + head.len());
    out.extend((head.len() as u64).to_le_bytes());
    out.extend(head);
    out
}

/// Serialises `entries` and `metadata` as a safetensors file.
pub fn serialize(entries: &[Entry<'_>], metadata: &BTreeMap<String, String>) -> Vec<u8> {
    let slots = entries.iter().map(|e| Slot {
        name: e.name,
        dtype: e.dtype,
        shape: e.shape.clone(),
        len: e.bytes.len(),
    });
    let mut out = header(slots, metadata);
    out.reserve(entries.iter().map(|e| e.bytes.len()).sum());
    for e in entries {
        out.extend_from_slice(e.bytes);
    }
    out
}

/// A whole file in memory, checked by the `safetensors` crate: its tensors and
/// its metadata (empty if it has none).
pub fn parse(bytes: &[u8]) -> Result<(SafeTensors<'_>, BTreeMap<String, String>), SafeTensorError> {
    let st = SafeTensors::deserialize(bytes)?;
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    let metadata = header.metadata().clone().unwrap_or_default();
    Ok((st, metadata.into_iter().collect()))
}

/// Why [`read_header`] failed: a read, or a header the crate would refuse.
#[derive(Debug)]
pub enum HeaderError {
    Io(io::Error),
    Format(SafeTensorError),
}

impl From<io::Error> for HeaderError {
    fn from(e: io::Error) -> Self {
        HeaderError::Io(e)
    }
}

impl From<SafeTensorError> for HeaderError {
    fn from(e: SafeTensorError) -> Self {
        HeaderError::Format(e)
    }
}

/// The largest header safetensors accepts (its `MAX_HEADER_SIZE`).
const MAX_HEADER_SIZE: usize = 100_000_000;

/// Fills `buf` from byte `pos` of `src` on.
pub(crate) fn read_at<R: Read + Seek + ?Sized>(
    src: &mut R,
    buf: &mut [u8],
    pos: u64,
) -> io::Result<()> {
    src.seek(SeekFrom::Start(pos))?;
    src.read_exact(buf)
}

/// What `SafeTensors::read_metadata` does, on a header read on its own: the
/// same checks in the same order and the same errors, without the whole file
/// in memory. Returns the header's JSON length and the parsed header; tensor
/// `t`'s data are bytes `8 + length + t.data_offsets` of the file.
pub(crate) fn read_header<R: Read + Seek + ?Sized>(
    src: &mut R,
) -> Result<(usize, Metadata), HeaderError> {
    let size = src.seek(SeekFrom::End(0))?;
    if size < 8 {
        return Err(SafeTensorError::HeaderTooSmall.into());
    }
    let mut arr = [0u8; 8];
    read_at(src, &mut arr, 0)?;
    let n: usize = u64::from_le_bytes(arr)
        .try_into()
        .map_err(|_| SafeTensorError::HeaderTooLarge)?;
    if n > MAX_HEADER_SIZE {
        return Err(SafeTensorError::HeaderTooLarge.into());
    }
    let stop = n
        .checked_add(8)
        .ok_or(SafeTensorError::InvalidHeaderLength)?;
    if stop as u64 > size {
        return Err(SafeTensorError::InvalidHeaderLength.into());
    }
    let mut head = vec![0u8; n];
    read_at(src, &mut head, 8)?;
    let string = std::str::from_utf8(&head).map_err(|_| SafeTensorError::InvalidHeader)?;
    let metadata: Metadata =
        serde_json::from_str(string).map_err(|_| SafeTensorError::InvalidHeaderDeserialization)?;
    // Metadata::validate: the tensors, by offset, tile the data contiguously
    // from 0, each exactly shape x dtype bytes long.
    let mut tensors: Vec<(String, &TensorInfo)> = metadata.tensors().into_iter().collect();
    tensors.sort_by(|a, b| (a.1.data_offsets, &a.0).cmp(&(b.1.data_offsets, &b.0)));
    let mut start = 0usize;
    for (name, info) in &tensors {
        let (s, e) = info.data_offsets;
        if s != start || e < s {
            return Err(SafeTensorError::InvalidOffset(name.clone()).into());
        }
        start = e;
        let nbytes = info
            .shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .and_then(|n| n.checked_mul(info.dtype.size()))
            .ok_or(SafeTensorError::ValidationOverflow)?;
        if e - s != nbytes {
            return Err(SafeTensorError::TensorInvalidInfo.into());
        }
    }
    // The data must end exactly at the end of the file.
    if start.checked_add(stop).map(|end| end as u64) != Some(size) {
        return Err(SafeTensorError::MetadataIncompleteBuffer.into());
    }
    Ok((n, metadata))
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let (st, meta) = parse(&bytes).unwrap();
        assert_eq!(st.tensor("w").unwrap().data(), &a[..]);
        assert_eq!(st.tensor("n").unwrap().shape(), &[] as &[usize]);
        assert_eq!(meta["mid"], "value of mid");
        // The header read on its own agrees with the crate's.
        let (n, header) = read_header(&mut io::Cursor::new(&bytes[..])).unwrap();
        let (n2, header2) = SafeTensors::read_metadata(&bytes).unwrap();
        assert_eq!((n, header.metadata()), (n2, header2.metadata()));
        let w = header.info("w").unwrap();
        let mut back = vec![0u8; a.len()];
        read_at(
            &mut io::Cursor::new(&bytes[..]),
            &mut back,
            (8 + n + w.data_offsets.0) as u64,
        )
        .unwrap();
        assert_eq!(back, a);
    }
}
