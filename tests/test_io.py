"""Image files in and out (dmdctrl/io.py): round trips against the original arrays."""

import os
import pickle

import numpy as np
import pytest

import dmdctrl as dc

pytest.importorskip("tifffile")
pytest.importorskip("h5py")
pytest.importorskip("zarr")
pytest.importorskip("imageio")

FORMATS = ["run.zarr", "run.h5", "run.tif", "run.npy"]


@pytest.fixture
def images():
    return np.random.default_rng(3).standard_normal((7, 6, 5)).astype(np.float32)


@pytest.mark.parametrize("name", FORMATS)
def test_round_trip_is_exact_for_float32(tmp_path, images, name):
    path = dc.write_images(tmp_path / name, images)
    stack = dc.read_images(path)
    assert isinstance(stack, dc.ImageStack)
    assert stack.shape == images.shape and len(stack) == 7
    back = np.asarray(stack)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(back, images)
    # no temporary sibling is left behind
    assert sorted(os.listdir(tmp_path)) == [name]


@pytest.mark.parametrize("name", FORMATS)
def test_crop_frames_scale_match_numpy_slicing(tmp_path, images, name):
    path = dc.write_images(tmp_path / name, images)
    stack = dc.read_images(path, crop=((1, 5), slice(0, 4, 2)),
                           frames=slice(6, 0, -2), scale=(0.5, 4.0),
                           dtype=np.float64)
    expected = (images[6:0:-2, 1:5, 0:4:2].astype(np.float64) - 0.5) / 4.0
    assert stack.shape == expected.shape
    np.testing.assert_array_equal(stack[:], expected)
    # single frames, sub-slices and pixel indices read the same values
    np.testing.assert_array_equal(stack[1], expected[1])
    np.testing.assert_array_equal(stack[-1, 2, 1], expected[-1, 2, 1])
    np.testing.assert_array_equal(stack[1:, :, 0], expected[1:, :, 0])
    # the stack holds no open file: it pickles and reads after unpickling
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(stack))[:], expected)


def test_celsius_conversion(tmp_path, images):
    celsius = 20.0 + 10.0 * images
    path = dc.write_images(tmp_path / "c.npy", celsius.astype(np.float64))
    np.testing.assert_allclose(dc.read_images(path, celsius=True)[:],
                               dc.celsius_to_scaled(celsius), rtol=1e-6, atol=1e-6)


def test_hdf5_reads_lazily_only_requested_frames(tmp_path, images, monkeypatch):
    path = dc.write_images(tmp_path / "run.h5", images)
    stack = dc.read_images(path)
    calls = []
    read = type(stack.source).read
    monkeypatch.setattr(type(stack.source), "read",
                        lambda self, *key: calls.append(key) or read(self, *key))
    np.testing.assert_array_equal(stack[2:4], images[2:4])
    assert calls == [(slice(2, 4, 1), slice(0, 6, 1), slice(0, 5, 1))]


def test_frame_folder_and_glob(tmp_path, images):
    import imageio.v3 as iio
    import tifffile

    counts = (np.arange(5 * 6 * 5).reshape(5, 6, 5) % 250).astype(np.uint8)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, frame in enumerate(counts):
        iio.imwrite(folder / f"frame_{k:03d}.png", frame)
        tifffile.imwrite(tmp_path / f"t_{k:03d}.tif", frame)
    np.testing.assert_array_equal(dc.read_images(folder)[:], counts)
    stack = dc.read_images(tmp_path / "t_*.tif", frames=(1, None, 2))
    np.testing.assert_array_equal(stack[:], counts[1::2])


def test_rgb_frames_become_luma(tmp_path):
    import imageio.v3 as iio

    rgb = np.random.default_rng(1).integers(0, 255, (4, 3, 3), dtype=np.uint8)
    iio.imwrite(tmp_path / "a.png", rgb)
    expected = rgb @ np.array([0.299, 0.587, 0.114])
    np.testing.assert_allclose(dc.read_images(tmp_path / "a.png", dtype=float)[0],
                               expected)


def test_several_datasets_need_a_name(tmp_path, images):
    import h5py

    path = tmp_path / "two.h5"
    with h5py.File(path, "w") as handle:
        handle["a"] = images
        handle["group/b"] = images[::-1]
    with pytest.raises(ValueError, match=r"dataset.*\['a', 'group/b'\]"):
        dc.read_images(path)
    np.testing.assert_array_equal(dc.read_images(path, dataset="group/b")[:],
                                  images[::-1])
    with pytest.raises(ValueError, match="dataset 'c'"):
        dc.read_images(path, dataset="c")


def test_video_round_trip_if_ffmpeg(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v3 as iio

    frames = np.zeros((5, 32, 32, 3), np.uint8)
    frames[:, 8:24, 8:24] = 200
    iio.imwrite(tmp_path / "v.mp4", frames, plugin="FFMPEG", fps=5)
    stack = dc.read_images(tmp_path / "v.mp4")
    assert stack.shape[0] >= 1 and stack.shape[1:] == (32, 32)
    assert abs(float(stack[0][16, 16]) - 200) < 20


def test_bad_arguments_name_themselves(tmp_path, images):
    path = dc.write_images(tmp_path / "run.npy", images)
    with pytest.raises(ValueError, match="path_or_pattern"):
        dc.read_images(tmp_path / "missing.tif")
    with pytest.raises(ValueError, match="crop"):
        dc.read_images(path, crop=(slice(9, 12), slice(None)))
    with pytest.raises(ValueError, match="crop"):
        dc.read_images(path, crop=3)
    with pytest.raises(ValueError, match="frames"):
        dc.read_images(path, frames=(10, 20, 1))
    with pytest.raises(ValueError, match="frames"):
        dc.read_images(path, frames="1:3")
    with pytest.raises(ValueError, match="frames"):
        dc.read_images(path, frames=(1, 2, 3, 4))
    np.testing.assert_array_equal(dc.read_images(path, frames=(2, None))[:],
                                  images[2:])
    with pytest.raises(ValueError, match="scale"):
        dc.read_images(path, scale=(0.0, 0.0))
    with pytest.raises(ValueError, match="scale or celsius"):
        dc.read_images(path, scale=(0.0, 1.0), celsius=True)
    with pytest.raises(TypeError, match="dtype"):
        dc.read_images(path, dtype=int)
    with pytest.raises(ValueError, match="images"):
        dc.write_images(tmp_path / "x.npy", images[0])
    with pytest.raises(ValueError, match="path"):
        dc.write_images(tmp_path / "x.bmp", images)
    with pytest.raises(ValueError, match="dataset"):
        dc.write_images(tmp_path / "x.h5", images, dataset="")
    with pytest.raises(FileExistsError, match="path"):
        dc.write_images(tmp_path / "y.zarr", images)
        dc.write_images(tmp_path / "y.zarr", images)


def test_read_inputs_npy_and_transposed_csv(tmp_path):
    u = np.random.default_rng(0).random((3, 10))
    np.save(tmp_path / "u.npy", u)
    np.testing.assert_array_equal(dc.read_inputs(tmp_path / "u.npy"), u)
    np.savetxt(tmp_path / "u.csv", u.T, delimiter=",", header="a,b,c")
    np.testing.assert_allclose(dc.read_inputs(tmp_path / "u.csv"), u, rtol=1e-15)
    np.save(tmp_path / "one.npy", u[0])
    assert dc.read_inputs(tmp_path / "one.npy").shape == (1, 10)
    (tmp_path / "bad.csv").write_text("1,2\n3,x\n")
    with pytest.raises(ValueError, match="path"):
        dc.read_inputs(tmp_path / "bad.csv")
    with pytest.raises(ValueError, match="path"):
        dc.read_inputs(tmp_path / "u.txt")


def test_fit_dmdc_takes_the_stack_as_its_array(tmp_path):
    rng = np.random.default_rng(5)
    images, u = rng.random((30, 8, 9)), rng.random((2, 29))
    stack = dc.read_images(dc.write_images(tmp_path / "s.zarr", images),
                           dtype=np.float64)
    # An ImageStack is fitted out of core (issue 12, section 2): the same
    # model to round-off, not bit for bit.
    lazy, in_memory = (dc.fit_dmdc(stack, u, 3, 4).markov_parameters(5),
                       dc.fit_dmdc(images, u, 3, 4).markov_parameters(5))
    np.testing.assert_allclose(lazy, in_memory, rtol=0,
                               atol=1e-10 * np.abs(in_memory).max())
    with pytest.raises(ValueError, match="copy"):
        np.asarray(stack, copy=False) if np.lib.NumpyVersion(np.__version__) >= "2.0.0" \
            else stack.__array__(copy=False)


def test_missing_reader_names_the_extra(tmp_path, images, monkeypatch):
    import importlib

    real = importlib.import_module

    def refuse_h5py(name, *args):
        if name == "h5py":
            raise ImportError("no h5py")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", refuse_h5py)
    with pytest.raises(ImportError, match=r"pip install dmdctrl\[io\]"):
        dc.write_images(tmp_path / "x.h5", images)


@pytest.mark.parametrize("suffix", [".zarr", ".h5"])
def test_write_simulation_streams_the_window(tmp_path, suffix):
    pytest.importorskip("zarr" if suffix == ".zarr" else "h5py")
    plant = dc.HeatPlant2D(grid_shape=14, heater_positions=[[4, 4], [9, 9]],
                           window=((2, 12), (1, 13)))
    u = dc.random_steps(2, 75, hold=10, seed=2)
    x0 = plant.state_to_grid(0.1 * np.ones(plant.n_states))
    path = dc.write_simulation(tmp_path / f"run{suffix}", plant, u, x0=x0,
                               chunk_steps=16, dtype=np.float64)
    frames = dc.read_images(path, dtype=np.float64)[:]
    expected = plant.observe(plant.simulate(u, x0=x0))
    assert frames.shape == expected.shape == (76, 10, 12)
    np.testing.assert_allclose(frames, expected, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="chunk_steps"):
        dc.write_simulation(tmp_path / "b.zarr", plant, u, chunk_steps=0)
    with pytest.raises(ValueError, match="write_simulation writes"):
        dc.write_simulation(tmp_path / "b.tif", plant, u)
    if suffix == ".zarr":
        with pytest.raises(FileExistsError):
            dc.write_simulation(path, plant, u)


def _stored_chunks(path):
    import h5py
    import zarr

    if str(path).endswith(".zarr"):
        return tuple(zarr.open_group(str(path), mode="r")["images"].chunks)
    with h5py.File(path, "r") as h5:
        return h5["images"].chunks


@pytest.mark.parametrize("name", ["run.zarr", "run.h5"])
@pytest.mark.parametrize("chunks", ["rows", "frames", (3, 2, 5)])
def test_chunking_round_trip_and_layout(tmp_path, images, name, chunks):
    path = dc.write_images(tmp_path / name, images, chunks=chunks)
    np.testing.assert_array_equal(np.asarray(dc.read_images(path)), images)
    stored = _stored_chunks(path)
    if chunks == "rows":
        # bands of whole rows over all frames that this small stack allows,
        # the bands of ImageStack.to_dask's default blocks
        default = dc.read_images(path).to_dask().chunks
        assert stored == (7, default[1][0], 5)
    elif chunks == "frames":
        assert stored == ((7, 6, 5) if name.endswith(".zarr") else (1, 6, 5))
    else:
        assert stored == chunks


def test_row_chunks_align_with_the_fit_blocks(tmp_path):
    # a stack whose default dask blocks are several bands of rows
    m, height, width = 2100, 40, 400
    rows = dc.io._BLOCK_BYTES // (m * width * 8)
    assert 1 <= rows < height
    frames, band, columns = dc.io._chunk_shape((m, height, width), np.float32,
                                               "rows")
    assert (band, columns) == (rows, width)
    assert frames * band * width * 4 <= dc.io._CHUNK_BYTES
    # every chunk lies inside one block of the fit: read once per pass
    blocks = np.cumsum((0,) + tuple([rows] * (height // rows)
                                    + ([height % rows] if height % rows else [])))
    assert set(range(0, height, band)) <= set(blocks.tolist())


def test_bad_chunks_name_themselves(tmp_path, images):
    for bad in ("bands", (2, 2), (0, 2, 2), (2.0, 2, 2), [2, 2, 2]):
        with pytest.raises(ValueError, match="chunks must be"):
            dc.write_images(tmp_path / "bad.zarr", images, chunks=bad)
    for name in ("run.tif", "run.npy"):
        with pytest.raises(ValueError, match="chunks: .* no chunks"):
            dc.write_images(tmp_path / name, images, chunks="frames")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("chunks", ["rows", "frames"])
def test_fit_of_a_store_written_either_way_is_the_same(tmp_path, chunks):
    pytest.importorskip("dask")
    plant = dc.HeatPlant2D(grid_shape=14, heater_positions=[[4, 4], [9, 9]],
                           window=((1, 13), (1, 13)))
    u = dc.random_steps(2, 300, hold=10, seed=2)
    images = plant.observe(plant.simulate(u)).astype(np.float32)
    path = dc.write_images(tmp_path / "run.zarr", images, chunks=chunks)
    lazy = dc.fit_dmdc(dc.read_images(path), u, r=6, s=8)
    memory = dc.fit_dmdc(images, u, r=6, s=8, svd_method="gram")
    a, b = lazy.markov_parameters(6), memory.markov_parameters(6)
    assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max()
