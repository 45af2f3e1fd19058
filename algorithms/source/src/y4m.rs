//! YUV4MPEG2 (y4m) streams: the header, and frames read one at a time with
//! the luma plane kept, so that `ffmpeg -f yuv4mpegpipe` pipes into the
//! pipeline. Every malformation is an error naming what was wrong.

use std::io::Read;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum Y4mError {
    #[error("y4m: not a YUV4MPEG2 stream (the first bytes are {0:?})")]
    Magic(String),
    #[error("y4m: the header line is longer than 1024 bytes or not ended")]
    HeaderTooLong,
    #[error("y4m header: {0}")]
    Header(String),
    #[error("y4m: unsupported colour space `{0}` (expected mono, 420*, 422, 444)")]
    Colour(String),
    #[error("y4m frame {frame}: expected `FRAME`, got {got:?}")]
    FrameMarker { frame: u64, got: String },
    #[error("y4m frame {frame}: the stream ends after {got} of {want} bytes")]
    Truncated { frame: u64, got: usize, want: usize },
    #[error("y4m: {0}")]
    Io(String),
}

/// A parsed stream header.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub width: usize,
    pub height: usize,
    /// Frames per second, if the header says (F<num>:<den>).
    pub fps: Option<f64>,
    /// Bytes of the chroma planes that follow the luma plane of a frame.
    pub chroma_bytes: usize,
}

impl Header {
    pub fn luma_bytes(&self) -> usize {
        self.width * self.height
    }
}

/// Parses the header line (without its newline).
pub fn parse_header(line: &[u8]) -> Result<Header, Y4mError> {
    let text = std::str::from_utf8(line).map_err(|_| Y4mError::Header("not ASCII".into()))?;
    let mut fields = text.split(' ');
    if fields.next() != Some("YUV4MPEG2") {
        return Err(Y4mError::Magic(text.chars().take(10).collect()));
    }
    let (mut w, mut h, mut fps, mut colour) = (None, None, None, "420jpeg".to_string());
    for f in fields.filter(|f| !f.is_empty()) {
        let (tag, v) = f.split_at(1);
        match tag {
            "W" => w = Some(dim(v, "W")?),
            "H" => h = Some(dim(v, "H")?),
            "F" => {
                let (n, d) = v
                    .split_once(':')
                    .ok_or_else(|| Y4mError::Header(format!("frame rate `{v}` is not N:D")))?;
                let (n, d): (u32, u32) = (
                    n.parse()
                        .map_err(|_| Y4mError::Header(format!("frame rate `{v}`")))?,
                    d.parse()
                        .map_err(|_| Y4mError::Header(format!("frame rate `{v}`")))?,
                );
                if n > 0 && d > 0 {
                    fps = Some(n as f64 / d as f64);
                }
            }
            "C" => colour = v.to_string(),
            // Interlacing, aspect ratio and extensions do not change the
            // frame size.
            "I" | "A" | "X" => {}
            _ => return Err(Y4mError::Header(format!("unknown field `{f}`"))),
        }
    }
    let width = w.ok_or_else(|| Y4mError::Header("no width (W)".into()))?;
    let height = h.ok_or_else(|| Y4mError::Header("no height (H)".into()))?;
    let (cw, ch) = (width.div_ceil(2), height.div_ceil(2));
    let chroma_bytes = match colour.as_str() {
        "mono" => 0,
        c if c.starts_with("420") => 2 * cw * ch,
        "422" => 2 * cw * height,
        "444" => 2 * width * height,
        c => return Err(Y4mError::Colour(c.to_string())),
    };
    Ok(Header {
        width,
        height,
        fps,
        chroma_bytes,
    })
}

fn dim(v: &str, tag: &str) -> Result<usize, Y4mError> {
    match v.parse::<usize>() {
        Ok(n) if (1..=16384).contains(&n) => Ok(n),
        _ => Err(Y4mError::Header(format!(
            "{tag} `{v}` is not a size in 1..=16384"
        ))),
    }
}

/// Reads up to and including `\n` into `line` (without it). Returns false
/// at the end of the stream with no byte read.
fn read_line(r: &mut impl Read, line: &mut Vec<u8>, max: usize) -> Result<bool, Y4mError> {
    line.clear();
    let mut b = [0u8; 1];
    loop {
        match r.read(&mut b) {
            // A last line without its newline is judged by its content.
            Ok(0) => return Ok(!line.is_empty()),
            Ok(_) if b[0] == b'\n' => return Ok(true),
            Ok(_) => {
                if line.len() >= max {
                    return Err(Y4mError::HeaderTooLong);
                }
                line.push(b[0]);
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {
                return Err(Y4mError::Io("interrupted".into()));
            }
            Err(e) => return Err(Y4mError::Io(e.to_string())),
        }
    }
}

/// Fills `buf` from `r`; returns how many bytes were read before the end
/// of the stream. An EINTR is an error (the stop signal).
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> Result<usize, Y4mError> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {
                return Err(Y4mError::Io("interrupted".into()));
            }
            Err(e) => return Err(Y4mError::Io(e.to_string())),
        }
    }
    Ok(n)
}

/// A y4m stream being read.
pub struct Reader<R> {
    input: R,
    pub header: Header,
    line: Vec<u8>,
    discard: Vec<u8>,
    frame: u64,
}

/// Reads the header line of a stream and parses it, reading byte by byte:
/// nothing after the line is consumed, so another reader of the same file
/// (the source process, after the launcher sized the pipeline from it)
/// goes on with the frames. Returns the header and its line.
pub fn read_header(input: &mut impl Read) -> Result<(Header, String), Y4mError> {
    let mut line = Vec::with_capacity(1024);
    if !read_line(input, &mut line, 1024)? {
        return Err(Y4mError::Magic(String::new()));
    }
    let header = parse_header(&line)?;
    Ok((header, String::from_utf8_lossy(&line).into_owned()))
}

impl<R: Read> Reader<R> {
    pub fn new(mut input: R) -> Result<Self, Y4mError> {
        let (header, _) = read_header(&mut input)?;
        Ok(Self::after_header(input, header))
    }

    /// A reader of a stream whose header was already read (`read_header`).
    pub fn after_header(input: R, header: Header) -> Self {
        let discard = vec![0; header.chroma_bytes.min(1 << 20)];
        Reader {
            input,
            header,
            line: Vec::with_capacity(1024),
            discard,
            frame: 0,
        }
    }

    /// Reads the next frame's luma plane into `luma` (`width × height`
    /// bytes); Ok(false) at the end of the stream.
    pub fn next_frame(&mut self, luma: &mut [u8]) -> Result<bool, Y4mError> {
        let frame = self.frame;
        if !read_line(&mut self.input, &mut self.line, 1024)? {
            return Ok(false);
        }
        if !self.line.starts_with(b"FRAME") {
            return Err(Y4mError::FrameMarker {
                frame,
                got: String::from_utf8_lossy(&self.line[..self.line.len().min(16)]).into(),
            });
        }
        let want = self.header.luma_bytes();
        let got = read_full(&mut self.input, &mut luma[..want])?;
        if got < want {
            return Err(Y4mError::Truncated { frame, got, want });
        }
        let mut left = self.header.chroma_bytes;
        while left > 0 {
            let k = left.min(self.discard.len());
            let got = read_full(&mut self.input, &mut self.discard[..k])?;
            if got < k {
                return Err(Y4mError::Truncated {
                    frame,
                    got: want + self.header.chroma_bytes - left + got,
                    want: want + self.header.chroma_bytes,
                });
            }
            left -= k;
        }
        self.frame += 1;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(header: &str, frames: &[Vec<u8>]) -> Vec<u8> {
        let mut s = format!("{header}\n").into_bytes();
        for f in frames {
            s.extend_from_slice(b"FRAME\n");
            s.extend_from_slice(f);
        }
        s
    }

    #[test]
    fn reads_luma_of_420_and_mono() {
        let f: Vec<u8> = (0..4 * 2).map(|i| i as u8).chain([9u8; 4]).collect();
        let s = stream("YUV4MPEG2 W4 H2 F30:1 Ip A1:1 C420jpeg", &[f.clone(), f]);
        let mut r = Reader::new(&s[..]).unwrap();
        assert_eq!(r.header.fps, Some(30.0));
        let mut luma = [0u8; 8];
        assert!(r.next_frame(&mut luma).unwrap());
        assert_eq!(luma, [0, 1, 2, 3, 4, 5, 6, 7]);
        assert!(r.next_frame(&mut luma).unwrap());
        assert!(!r.next_frame(&mut luma).unwrap());
        let s = stream("YUV4MPEG2 W2 H2 Cmono", &[vec![1, 2, 3, 4]]);
        let mut r = Reader::new(&s[..]).unwrap();
        let mut luma = [0u8; 4];
        assert!(r.next_frame(&mut luma).unwrap());
        assert_eq!(luma, [1, 2, 3, 4]);
    }

    #[test]
    fn malformed_streams_are_named() {
        assert!(matches!(
            Reader::new(&b"RIFF...."[..]),
            Err(Y4mError::Magic(_))
        ));
        assert!(matches!(
            Reader::new(&b"YUV4MPEG2 W0 H2\n"[..]),
            Err(Y4mError::Header(_))
        ));
        assert!(matches!(
            Reader::new(&b"YUV4MPEG2 H2\n"[..]),
            Err(Y4mError::Header(_))
        ));
        assert!(matches!(
            Reader::new(&b"YUV4MPEG2 W2 H2 C411\n"[..]),
            Err(Y4mError::Colour(_))
        ));
        let mut s = stream("YUV4MPEG2 W2 H2 Cmono", &[vec![1, 2, 3, 4]]);
        s.truncate(s.len() - 1);
        let mut r = Reader::new(&s[..]).unwrap();
        assert_eq!(
            r.next_frame(&mut [0; 4]),
            Err(Y4mError::Truncated {
                frame: 0,
                got: 3,
                want: 4
            })
        );
        let s = b"YUV4MPEG2 W2 H2 Cmono\nFRAMX\n1234".to_vec();
        let mut r = Reader::new(&s[..]).unwrap();
        assert!(matches!(
            r.next_frame(&mut [0; 4]),
            Err(Y4mError::FrameMarker { .. })
        ));
    }
}
