"""Benchmark: reading an image stack through ``read_images`` vs the format's own reader.

The reference experiment's size (4001 frames of 50 x 50 float32, 40 MB) is
written once per format with :func:`dmdctrl.write_images`; then the whole
stack and a 50-frame window are read through the lazy ``ImageStack`` and
through the peer (``zarr.open(...)[:]``, ``h5py``'s ``dataset[:]``,
``tifffile.imread``, a copy out of ``numpy.load(mmap_mode='r')``) in the same run.  The ratio is the cost
of the wrapper (opening the file per read, the dtype conversion).

Run: ``python benchmarks/bench_io.py``
"""
import os
import tempfile

import numpy as np

import dmdctrl as dc
from _timing import timed


def _peers():
    import h5py
    import tifffile
    import zarr

    def hdf5(path, frames):
        with h5py.File(path, "r") as handle:
            return handle["images"][frames]

    return {"run.zarr": lambda path, frames: zarr.open(path, mode="r")["images"][frames],
            "run.h5": hdf5,
            "run.tif": lambda path, frames: tifffile.imread(path)[frames],
            # a copy out of the map, as read_images returns
            "run.npy": lambda path, frames: np.array(np.load(path, mmap_mode="r")[frames])}


def main():
    print(f"load average (1, 5, 15 min): {os.getloadavg()}")
    images = np.random.default_rng(0).random((4001, 50, 50), dtype=np.float32)
    print(f"stack {images.shape} float32, {images.nbytes / 1e6:.0f} MB")
    print(f"{'format':10} {'frames':>8} {'read_images':>12} {'peer':>9} {'ratio':>6}")
    with tempfile.TemporaryDirectory() as folder:
        for name, peer in _peers().items():
            path = os.path.join(folder, name)
            _, write_time, _ = timed(lambda: dc.write_images(path, images), 1)
            stack = dc.read_images(path)
            for label, frames in (("all", slice(None)), ("2000:2050", slice(2000, 2050))):
                ours, ours_time, _ = timed(lambda: stack[frames], 5)
                theirs, peer_time, _ = timed(lambda: np.asarray(peer(path, frames)), 5)
                assert np.array_equal(ours, theirs)
                print(f"{name:10} {label:>8} {ours_time * 1e3:10.1f} ms "
                      f"{peer_time * 1e3:6.1f} ms {ours_time / peer_time:6.2f}")
            print(f"{name:10} write {write_time * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
