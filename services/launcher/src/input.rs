//! Sizing a pipeline from its input: a y4m stream's header (read from
//! stdin, byte by byte, so the source goes on with the frames that
//! follow), or the first readable image of an image sequence. The
//! launcher does this before it starts any process, because the shared
//! memory of every topic is sized for the largest frame.

use std::mem::ManuallyDrop;
use std::os::fd::FromRawFd;

use anyhow::{Result, bail};
use skelstream_runtime::config::{MAX_SIDE, PipelineConfig};
use skelstream_runtime::stage::{install_stop_handlers, stop_requested};
use skelstream_source::SourceKind;

/// What the input said.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sized {
    /// The frame size, now in `config.pipeline.width/height`.
    Frames(usize, usize),
    /// The synthetic source draws at the configured size.
    Configured,
    /// A stop signal came while waiting for the input's first bytes.
    Stopped,
}

/// Sets `config.pipeline.width/height` from the input of a y4m or images
/// source (and, for y4m, `source.stream_header`). The maximum frame size
/// is left as configured: 0 (the default) then means the input's size.
pub fn size_from_input(config: &mut PipelineConfig) -> Result<Sized> {
    let (w, h) = match config.source.kind {
        SourceKind::Synthetic => return Ok(Sized::Configured),
        SourceKind::Y4m => {
            // A Ctrl-C while the input is silent interrupts the read.
            install_stop_handlers();
            // SAFETY: fd 0 stays open for the whole process; ManuallyDrop
            // keeps this File from closing it. Unbuffered (unlike
            // `std::io::stdin`), so the read stops at the header's newline;
            // a `File` read returns EINTR rather than retrying it.
            let mut stdin = ManuallyDrop::new(unsafe { std::fs::File::from_raw_fd(0) });
            let stdin: &mut std::fs::File = &mut stdin;
            match skelstream_source::y4m::read_header(stdin) {
                Ok((header, line)) => {
                    config.source.stream_header = line;
                    (header.width, header.height)
                }
                Err(_) if stop_requested() => return Ok(Sized::Stopped),
                Err(e) => bail!("stdin: {e}"),
            }
        }
        SourceKind::Images => {
            let files = skelstream_source::images::list(&config.source.path)
                .map_err(|e| anyhow::anyhow!("config field `source.path`: {e}"))?;
            let mut errors = Vec::new();
            let size = files.iter().find_map(|f| match image::image_dimensions(f) {
                Ok((w, h)) => Some((w as usize, h as usize)),
                Err(e) => {
                    errors.push(format!("{}: {e}", f.display()));
                    None
                }
            });
            match size {
                Some(s) => s,
                None => bail!(
                    "source.path: none of the {} images can be read ({})",
                    files.len(),
                    errors.join("; ")
                ),
            }
        }
    };
    let side = 16..=MAX_SIDE as usize;
    if !side.contains(&w) || !side.contains(&h) {
        bail!(
            "the input's frames are {w}x{h}: each side must be in {}..={}",
            side.start(),
            side.end()
        );
    }
    config.pipeline.width = w as u32;
    config.pipeline.height = h as u32;
    Ok(Sized::Frames(w, h))
}
