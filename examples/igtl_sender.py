"""An OpenIGTLink server that sends a moving 3D phantom as IMAGE messages, as a live 3D
ultrasound or an image-guided therapy system would (docs/sources.md).

    python examples/igtl_sender.py                  # port 18944, 5 images a second
    lfdvr view igtl://127.0.0.1:18944               # in another terminal

The phantom is an ellipsoidal shell with a bright ball circling inside it, on a grid
turned 20 degrees about the scanner's superior axis, in LPS (OpenIGTLink's usual world),
so that a viewer that ignores the IJK-to-world matrix shows it upright and unturned.
Needs pyigtl (pip install 'lfdvr[streams]').
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def phantom(size: int, t: float, dtype=np.uint8) -> np.ndarray:
    """(k, j, i) voxels at time t (seconds): a shell and a ball circling once in 4 s."""
    n = np.linspace(-1.0, 1.0, size, dtype=np.float32)
    z, y, x = np.meshgrid(n, n, n, indexing="ij")
    r = np.sqrt((x / 0.9) ** 2 + (y / 0.7) ** 2 + (z / 0.8) ** 2)
    shell = np.exp(-(((r - 0.85) / 0.06) ** 2))
    a = 2 * math.pi * t / 4.0
    bx, by, bz = 0.4 * math.cos(a), 0.3 * math.sin(a), 0.2 * math.sin(2 * a)
    ball = np.exp(-((x - bx) ** 2 + (y - by) ** 2 + (z - bz) ** 2) / 0.03)
    v = np.clip(0.5 * shell + ball, 0.0, 1.0)
    if np.dtype(dtype).kind == "f":
        return v.astype(dtype)
    return (v * np.iinfo(dtype).max).astype(dtype)


def ijk_to_lps(size: int, spacing=(0.8, 0.8, 1.5), degrees: float = 20.0) -> np.ndarray:
    """The image's IJK-to-LPS matrix: columns turned about superior, scaled by spacing, and
    the grid centred at the origin."""
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    m = np.eye(4)
    m[:3, :3] = rot * np.asarray(spacing)
    m[:3, 3] = -m[:3, :3] @ np.full(3, (size - 1) / 2.0)
    return m


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--port", type=int, default=18944, help="port to serve (18944)")
    p.add_argument("--device", default="Phantom", help="device name of the images (Phantom)")
    p.add_argument("--size", type=int, default=48, help="voxels per side (48)")
    p.add_argument("--fps", type=float, default=5.0, help="images a second (5)")
    p.add_argument("--count", type=int, default=0, help="images to send, then exit (0: no end)")
    p.add_argument("--seconds", type=float, default=0.0, help="exit after this long (0: never)")
    p.add_argument(
        "--dtype", default="uint8", help="scalar type: uint8, int16, uint16, float32 (uint8)"
    )
    args = p.parse_args(argv)

    import pyigtl

    server = pyigtl.OpenIGTLinkServer(port=args.port, local_server=True)
    matrix = ijk_to_lps(args.size)
    print(f"igtl_sender: serving {args.device!r} on port {args.port}", flush=True)
    t0 = time.monotonic()
    sent = 0
    try:
        while args.count <= 0 or sent < args.count:
            now = time.monotonic() - t0
            if args.seconds and now > args.seconds:
                break
            if server.is_connected():
                image = phantom(args.size, now, np.dtype(args.dtype))
                message = pyigtl.ImageMessage(
                    image, ijk_to_world_matrix=matrix, device_name=args.device
                )
                server.send_message(message, wait=True)
                sent += 1
            time.sleep(1.0 / args.fps)
    finally:
        server.stop()
    print(f"igtl_sender: sent {sent} images", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
