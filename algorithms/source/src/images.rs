//! The files of an image sequence: a directory's images, or the files that
//! match a pattern with `*` and `?` in its last component, in name order.

use std::path::{Path, PathBuf};

const EXTENSIONS: [&str; 9] = [
    "png", "jpg", "jpeg", "pgm", "pbm", "ppm", "bmp", "tif", "tiff",
];

/// Whether `name` matches `pattern` (`*`: any run, `?`: one character).
pub fn matches(pattern: &[u8], name: &[u8]) -> bool {
    match (pattern.first(), name.first()) {
        (None, None) => true,
        (Some(b'*'), _) => {
            matches(&pattern[1..], name) || (!name.is_empty() && matches(pattern, &name[1..]))
        }
        (Some(b'?'), Some(_)) => matches(&pattern[1..], &name[1..]),
        (Some(p), Some(n)) if p == n => matches(&pattern[1..], &name[1..]),
        _ => false,
    }
}

/// The files of a sequence, sorted by name.
pub fn list(spec: &str) -> Result<Vec<PathBuf>, String> {
    let path = Path::new(spec);
    let (dir, pattern) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else {
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| format!("images {spec}: not a directory or a file pattern"))?;
        if !name.contains(['*', '?']) {
            return if path.is_file() {
                Ok(vec![path.to_path_buf()])
            } else {
                Err(format!("images {spec}: no such file or directory"))
            };
        }
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
        (
            dir.unwrap_or(Path::new(".")).to_path_buf(),
            Some(name.to_string()),
        )
    };
    let entries = std::fs::read_dir(&dir).map_err(|e| format!("images {}: {e}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            match &pattern {
                Some(pat) => matches(pat.as_bytes(), name.as_bytes()),
                None => p
                    .extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str())),
            }
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(format!("images {spec}: no image file"));
    }
    Ok(files)
}

/// Reads the image at `path` as gray, at `width × height`: resized if its
/// size differs (`smooth`: a triangle filter, else the nearest pixel).
/// An error names it as `what` and says why.
pub fn read_gray(
    path: &str,
    what: &str,
    width: usize,
    height: usize,
    smooth: bool,
) -> Result<Vec<u8>, String> {
    use image::imageops::{FilterType, resize};
    let img = image::open(path)
        .map_err(|e| format!("{what} {path}: {e}"))?
        .into_luma8();
    if (img.width() as usize, img.height() as usize) == (width, height) {
        return Ok(img.into_raw());
    }
    let filter = if smooth {
        FilterType::Triangle
    } else {
        FilterType::Nearest
    };
    Ok(resize(&img, width as u32, height as u32, filter).into_raw())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards() {
        assert!(matches(b"f*.png", b"f0001.png"));
        assert!(matches(b"f????.png", b"f0001.png"));
        assert!(!matches(b"f???.png", b"f0001.png"));
        assert!(matches(b"*", b""));
        assert!(!matches(b"*.png", b"a.jpg"));
        assert!(matches(b"a*b*c", b"aXbYbc"));
    }

    #[test]
    fn lists_in_name_order() {
        let dir = std::env::temp_dir().join(format!("skel-images-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for n in ["b.png", "a.png", "c.txt", "a2.PGM"] {
            std::fs::write(dir.join(n), b"x").unwrap();
        }
        let names = |v: Vec<PathBuf>| -> Vec<String> {
            v.iter()
                .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
                .collect()
        };
        assert_eq!(
            names(list(dir.to_str().unwrap()).unwrap()),
            ["a.png", "a2.PGM", "b.png"]
        );
        let pat = dir.join("*.png");
        assert_eq!(
            names(list(pat.to_str().unwrap()).unwrap()),
            ["a.png", "b.png"]
        );
        assert!(list(dir.join("*.gif").to_str().unwrap()).is_err());
        assert!(list("/nonexistent/skel").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
