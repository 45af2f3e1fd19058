//! Checks of the headers read from shared memory, before any stage trusts
//! them: another process wrote them, perhaps a broken or a rogue one.

use skelstream_protocol::{DistHeader, FrameHeader, pixel};

/// Why a frame is refused, if it is: an unknown pixel format, an empty
/// size or one beyond `max_pixels`, a stride below the width, or a payload
/// whose length is not `stride × height`.
pub fn frame(h: &FrameHeader, payload_len: usize, max_pixels: usize) -> Result<(), String> {
    let (w, ht, stride) = (h.width as u64, h.height as u64, h.stride as u64);
    let seq = h.head.seq;
    if h.format != pixel::MASK8 && h.format != pixel::GRAY8 {
        return Err(format!("frame {seq}: unknown pixel format {}", h.format));
    }
    if w == 0 || ht == 0 || w * ht > max_pixels as u64 {
        return Err(format!(
            "frame {seq}: size {w}x{ht} is empty or beyond the configured maximum of {max_pixels} pixels"
        ));
    }
    if stride < w || stride * ht != payload_len as u64 {
        return Err(format!(
            "frame {seq}: header says {w}x{ht} with stride {stride}, payload has {payload_len} bytes"
        ));
    }
    Ok(())
}

/// Why a distance map is refused, if it is: an empty size, one beyond
/// `max_pixels`, or a payload that is not `width × height` values.
pub fn distmap(h: &DistHeader, payload_len: usize, max_pixels: usize) -> Result<(), String> {
    let (w, ht) = (h.width as u64, h.height as u64);
    if w == 0 || ht == 0 || w * ht > max_pixels as u64 || w * ht != payload_len as u64 {
        return Err(format!(
            "distance map {}: header says {w}x{ht}, payload has {payload_len} values (maximum {max_pixels})",
            h.head.seq
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_checked() {
        let h = |w, ht, stride, format| FrameHeader {
            width: w,
            height: ht,
            stride,
            format,
            ..FrameHeader::default()
        };
        assert!(frame(&h(4, 2, 4, pixel::MASK8), 8, 100).is_ok());
        assert!(frame(&h(4, 2, 6, pixel::GRAY8), 12, 100).is_ok());
        assert!(frame(&h(4, 2, 4, 9), 8, 100).is_err());
        assert!(frame(&h(0, 2, 4, pixel::MASK8), 0, 100).is_err());
        assert!(frame(&h(4, 2, 3, pixel::MASK8), 6, 100).is_err());
        assert!(frame(&h(4, 2, 4, pixel::MASK8), 7, 100).is_err());
        assert!(frame(&h(20, 20, 20, pixel::MASK8), 400, 100).is_err());
        let huge = h(u32::MAX, u32::MAX, u32::MAX, pixel::MASK8);
        assert!(frame(&huge, 0, usize::MAX).is_err());
    }
}
