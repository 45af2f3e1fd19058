//! `skelstream classify`: nearest-neighbour categories of shapes from
//! their Reeb graphs, with a confusion matrix.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use skelstream_skeleton::classify::{NearestNeighbour, describe};

use crate::imageio::{self, SilhouetteArgs};

#[derive(clap::Args)]
pub struct Args {
    /// Training images: one subfolder per category.
    #[arg(long, value_name = "DIR")]
    train: PathBuf,
    /// Test images, in subfolders named as the training categories.
    #[arg(long, value_name = "DIR")]
    test: PathBuf,
    #[command(flatten)]
    silhouette: SilhouetteArgs,
}

/// The category folders of `dir` and their files, in name order.
fn categories(dir: &Path) -> Result<Vec<(String, Vec<PathBuf>)>> {
    let mut out = Vec::new();
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read folder {}", dir.display()))?;
    for e in entries {
        let e = e.with_context(|| format!("cannot read folder {}", dir.display()))?;
        if !e.path().is_dir() {
            continue;
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(e.path())
            .with_context(|| format!("cannot read folder {}", e.path().display()))?
            .filter_map(|f| f.ok().map(|f| f.path()))
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        out.push((e.file_name().to_string_lossy().into_owned(), files));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

pub fn run(args: Args) -> Result<()> {
    let train = categories(&args.train)?;
    if train.is_empty() {
        bail!(
            "training folder {} has no category subfolder",
            args.train.display()
        );
    }
    let names: Vec<String> = train.iter().map(|c| c.0.clone()).collect();
    let skipped = std::cell::Cell::new(0usize);
    // A file that cannot be read is reported, counted and skipped.
    let load = |path: &Path| match imageio::load_silhouette(path, args.silhouette)
        .and_then(|s| Ok(describe(&s.pixels, s.width, s.height)?))
    {
        Ok(d) => Some(d),
        Err(e) => {
            tracing::warn!("skipped: {e:#}");
            skipped.set(skipped.get() + 1);
            None
        }
    };
    let mut nn = NearestNeighbour::new();
    for (label, (_, files)) in train.iter().enumerate() {
        for f in files {
            if let Some(d) = load(f) {
                nn.add(label, d);
            }
        }
    }
    if nn.is_empty() {
        bail!("no readable training image under {}", args.train.display());
    }
    let k = names.len();
    let mut confusion = vec![vec![0usize; k]; k];
    for (name, files) in categories(&args.test)? {
        let Some(truth) = names.iter().position(|n| *n == name) else {
            tracing::warn!("skipped: test category `{name}` is not a training category");
            skipped.set(skipped.get() + files.len());
            continue;
        };
        for f in &files {
            if let Some(d) = load(f) {
                let (label, _) = nn.classify(&d).expect("the classifier has examples");
                confusion[truth][label] += 1;
            }
        }
    }
    let total: usize = confusion.iter().flatten().sum();
    if total == 0 {
        bail!(
            "no readable test image under {} in a training category",
            args.test.display()
        );
    }
    let right: usize = (0..k).map(|i| confusion[i][i]).sum();
    let width = names.iter().map(|n| n.len()).max().unwrap_or(1).max(5);
    println!("confusion matrix (rows: true category, columns: predicted)");
    print!("{:width$}", "");
    for n in &names {
        print!(" {n:>width$}");
    }
    println!();
    for (i, row) in confusion.iter().enumerate() {
        print!("{:width$}", names[i]);
        for v in row {
            print!(" {v:>width$}");
        }
        println!();
    }
    println!(
        "accuracy: {:.4} ({right}/{total}), {} file(s) skipped",
        right as f64 / total as f64,
        skipped.get()
    );
    Ok(())
}
