//! The wire format of skelstream over Zenoh, for the bridge and for any
//! remote consumer (Rust here; other languages read the same bytes, see
//! ARCHITECTURE.md).
//!
//! A message is the 8-byte tag `b"SKS"`, `0`, `u16` layout version ([`VERSION`]),
//! `u16` kind, all little-endian, then the protocol's own `#[repr(C)]`
//! bytes of the message (a frame: its `FrameHeader`, then its pixels).
//! Key expressions are `skelstream/<pipeline>/<topic>`.

pub mod process;

use skelstream_protocol::{FrameHeader, Pose, Skeleton, StageMetrics};

pub const MAGIC: [u8; 4] = *b"SKS\0";
pub const VERSION: u16 = 3;
pub const TAG_LEN: usize = 8;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u16)]
pub enum Kind {
    Pose = 1,
    Skeleton = 2,
    Metrics = 3,
    Frame = 4,
}

impl Kind {
    fn from_u16(v: u16) -> Option<Kind> {
        Some(match v {
            1 => Kind::Pose,
            2 => Kind::Skeleton,
            3 => Kind::Metrics,
            4 => Kind::Frame,
            _ => return None,
        })
    }
}

/// The key expression of a topic.
pub fn key(pipeline: &str, topic: &str) -> String {
    format!("skelstream/{pipeline}/{topic}")
}

/// Marker for the plain-number message types (any bit pattern valid).
pub trait Plain: Copy {}
impl Plain for Pose {}
impl Plain for Skeleton {}
impl Plain for StageMetrics {}
impl Plain for FrameHeader {}

fn bytes_of<T: Plain>(v: &T) -> &[u8] {
    // SAFETY: T is repr(C) plain numbers; viewing it as bytes is sound.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, size_of::<T>()) }
}

/// Writes a message into `out` (cleared first): tag, value, extra bytes.
pub fn encode<T: Plain>(kind: Kind, value: &T, extra: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(kind as u16).to_le_bytes());
    out.extend_from_slice(bytes_of(value));
    out.extend_from_slice(extra);
}

/// A new message (for a network send that takes ownership of its bytes).
pub fn message<T: Plain>(kind: Kind, value: &T, extra: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(TAG_LEN + size_of::<T>() + extra.len());
    encode(kind, value, extra, &mut out);
    out
}

#[derive(Debug, PartialEq, Eq)]
pub enum WireError {
    Short(usize),
    Magic,
    Version(u16),
    Kind(u16),
    Size { kind: Kind, len: usize },
}

impl std::fmt::Display for WireError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WireError::Short(n) => write!(f, "message of {n} bytes is shorter than its tag"),
            WireError::Magic => write!(f, "not a skelstream message (bad tag)"),
            WireError::Version(v) => write!(f, "layout version {v}, this build reads {VERSION}"),
            WireError::Kind(k) => write!(f, "unknown message kind {k}"),
            WireError::Size { kind, len } => {
                write!(f, "{kind:?} message of {len} bytes: wrong size")
            }
        }
    }
}

impl std::error::Error for WireError {}

/// The kind of a message and the bytes after its tag.
pub fn decode(bytes: &[u8]) -> Result<(Kind, &[u8]), WireError> {
    if bytes.len() < TAG_LEN {
        return Err(WireError::Short(bytes.len()));
    }
    if bytes[..4] != MAGIC {
        return Err(WireError::Magic);
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != VERSION {
        return Err(WireError::Version(version));
    }
    let k = u16::from_le_bytes([bytes[6], bytes[7]]);
    let kind = Kind::from_u16(k).ok_or(WireError::Kind(k))?;
    Ok((kind, &bytes[TAG_LEN..]))
}

/// A message's value (copied out: the bytes need not be aligned), and the
/// bytes after it.
pub fn value<T: Plain>(kind: Kind, body: &[u8], exact: bool) -> Result<(T, &[u8]), WireError> {
    let n = size_of::<T>();
    if body.len() < n || (exact && body.len() != n) {
        return Err(WireError::Size {
            kind,
            len: body.len(),
        });
    }
    // SAFETY: n bytes are there; T is plain numbers (any bytes valid);
    // read_unaligned needs no alignment.
    let v = unsafe { std::ptr::read_unaligned(body.as_ptr() as *const T) };
    Ok((v, &body[n..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let mut m = StageMetrics {
            stage: 2,
            processed: 77,
            ..StageMetrics::default()
        };
        m.compute.p99 = 5;
        let mut buf = Vec::new();
        encode(Kind::Metrics, &m, &[], &mut buf);
        let (k, body) = decode(&buf).unwrap();
        assert_eq!(k, Kind::Metrics);
        let (back, rest): (StageMetrics, _) = value(k, body, true).unwrap();
        assert_eq!(back, m);
        assert!(rest.is_empty());
        assert_eq!(decode(&buf[..5]), Err(WireError::Short(5)));
        let mut bad = buf.clone();
        bad[0] = b'X';
        assert_eq!(decode(&bad), Err(WireError::Magic));
        let mut bad = buf.clone();
        bad[4] = 9;
        assert_eq!(decode(&bad), Err(WireError::Version(9)));
        assert!(value::<StageMetrics>(k, &body[1..], true).is_err());
    }
}
