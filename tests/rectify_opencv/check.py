"""Undistorts the image the Rust test wrote with OpenCV and compares.

argv: a directory holding params.json (K, D, new_k, width, height),
src.png (the distorted image) and ours.png (HydraView's rectified one).
Runs cv2.initUndistortRectifyMap (R = I, P = new K) + cv2.remap
(INTER_LINEAR, constant black border) and prints one JSON line:
mean absolute difference over the mask, the mask's size, and how far
cv2.getOptimalNewCameraMatrix(alpha=0) is from the new K HydraView chose.

Mask: output pixels whose OpenCV source position lies at least one pixel
inside the distorted image ([1, w-2] x [1, h-2]); nearer the border the two
implementations blend with the black outside differently, and neither
holds scene there.
"""
import json
import sys

import cv2
import numpy as np

d = sys.argv[1]
p = json.load(open(f"{d}/params.json"))
w, h = p["width"], p["height"]
fx, fy, cx, cy = p["k"]
K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
D = np.array(p["d"], dtype=np.float64)  # k1 k2 p1 p2 k3, OpenCV order
nfx, nfy, ncx, ncy = p["new_k"]
P = np.array([[nfx, 0, ncx], [0, nfy, ncy], [0, 0, 1]], dtype=np.float64)

src = cv2.imread(f"{d}/src.png", cv2.IMREAD_COLOR)
ours = cv2.imread(f"{d}/ours.png", cv2.IMREAD_COLOR)
assert src is not None and ours is not None, "cannot read the PNGs"
assert src.shape == (h, w, 3) and ours.shape == (h, w, 3), (src.shape, ours.shape)

mapx, mapy = cv2.initUndistortRectifyMap(K, D, None, P, (w, h), cv2.CV_32FC1)
theirs = cv2.remap(src, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

mask = (mapx >= 1) & (mapx <= w - 2) & (mapy >= 1) & (mapy <= h - 2)
diff = np.abs(theirs.astype(np.int32) - ours.astype(np.int32))[mask]
opt, _ = cv2.getOptimalNewCameraMatrix(K, D, (w, h), 0)
k_dev = max(
    abs(opt[0, 0] - nfx), abs(opt[1, 1] - nfy), abs(opt[0, 2] - ncx), abs(opt[1, 2] - ncy)
)
print(
    json.dumps(
        {
            "mean_abs_diff": float(diff.mean()),
            "max_abs_diff": int(diff.max()),
            "p99_abs_diff": float(np.percentile(diff, 99)),
            "masked_pixels": int(mask.sum()),
            "total_pixels": int(w * h),
            "opencv_new_k": [opt[0, 0], opt[1, 1], opt[0, 2], opt[1, 2]],
            "new_k_max_deviation_px": float(k_dev),
            "opencv_version": cv2.__version__,
        }
    )
)
