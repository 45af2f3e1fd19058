"""Writes the real-image part of the benchmark corpus, bench/corpus/*.png:
gray versions of three photographs that ship with scikit-image (a person
in front of a real background twice, an animal once; all three are in
the public domain or CC0: see the notes of skimage.data.camera,
astronaut and chelsea). The benchmarks
threshold them (Otsu, as the frame source does) at every size of the
corpus. Run once: python3 bench/peers/corpus.py (after pip install -r
bench/peers/requirements.txt); the files are committed.
"""

import os

import numpy as np
import skimage.color
import skimage.data
import skimage.io

out = os.path.join(os.path.dirname(__file__), "..", "corpus")
os.makedirs(out, exist_ok=True)
for name, img in [
    ("cameraman", skimage.data.camera()),
    ("astronaut", skimage.data.astronaut()),
    ("chelsea", skimage.data.chelsea()),
]:
    if img.ndim == 3:
        img = (skimage.color.rgb2gray(img) * 255).round().astype(np.uint8)
    path = os.path.join(out, f"{name}.png")
    skimage.io.imsave(path, img, check_contrast=False)
    print(path, img.shape)
