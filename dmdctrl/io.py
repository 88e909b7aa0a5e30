"""Image stacks and heater commands from files, and image stacks to files.

:func:`read_images` opens a recording as an image stack ``(m, H, W)``:
a TIFF stack, a folder or glob pattern of TIFF/PNG frames, an HDF5 file, a
zarr store, a ``.npy`` file or (with imageio's ffmpeg plugin) a video.  The
result is an :class:`ImageStack` that reads only the frames it is asked for
(HDF5, zarr, uncompressed TIFF and ``.npy`` through a memory map, frame
files one by one); compressed TIFF stacks and videos are decoded into memory
when opened, because their formats offer no random access to a frame.
:func:`write_images` writes the reverse (zarr, HDF5, TIFF, ``.npy``),
atomically, and :func:`read_inputs` reads heater commands ``(q, T)``.

The optional readers live in the ``io`` extra (``pip install dmdctrl[io]``:
tifffile, h5py, zarr, imageio) and are imported only when a file needs them.
"""

import dataclasses
import glob
import io
import numbers
import os
import pathlib
import shutil
import tempfile

import numpy as np

from ._files import write_file_atomically

__all__ = ["ImageStack", "read_images", "write_images", "read_inputs",
           "write_simulation"]

_TIFF = (".tif", ".tiff")
_HDF5 = (".h5", ".hdf5", ".hdf", ".he5")
_FRAME_FILES = _TIFF + (".png",)
_VIDEO = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".mpg", ".mpeg")
# ITU-R BT.601 luma: colour frames (video, RGB PNG) become one intensity.
_LUMA = np.array([0.299, 0.587, 0.114])
# Default block of ImageStack.to_dask: 64 MiB as float64 (the fit's passes).
_BLOCK_BYTES = 64 * 2 ** 20


def _optional(module):
    """Import an optional reader, or say which extra installs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise ImportError(
            f"reading and writing this format needs the Python package "
            f"{module.split('.')[0]!r}: pip install dmdctrl[io]") from error


def _gray(frame, path):
    """A 2-D frame; colour (..., 3 or 4 channels) becomes BT.601 luma."""
    frame = np.asarray(frame)
    if frame.ndim == 3 and frame.shape[-1] in (3, 4):
        return frame[..., :3] @ _LUMA
    if frame.ndim != 2:
        raise ValueError(f"path {path!r}: a frame has shape {frame.shape}, "
                         "expected (H, W) or (H, W, 3)")
    return frame


# ------------------------------------------------------------------ sources
# A source is a small picklable description of where the raw stack lives;
# read(frames, rows, cols) opens the file, reads that block and closes it,
# so an ImageStack holds no open handle (and can cross process boundaries).

@dataclasses.dataclass(frozen=True)
class _ArraySource:
    kind: str          # 'hdf5', 'zarr', 'npy', 'tiff' or 'memory'
    path: str
    dataset: str = None
    shape: tuple = ()
    dtype: object = None
    array: object = dataclasses.field(default=None, repr=False, compare=False)

    def read(self, frames, rows, cols):
        if self.kind == "memory":
            return np.asarray(self.array[frames, rows, cols])
        if self.kind == "hdf5":
            h5py = _optional("h5py")
            with h5py.File(self.path, "r") as handle:
                return np.asarray(handle[self.dataset][frames, rows, cols])
        if self.kind == "zarr":
            return np.asarray(_open_zarr(self.path, self.dataset)[frames, rows, cols])
        if self.kind == "npy":
            return np.array(_as_stack(np.load(self.path, mmap_mode="r"))[frames, rows, cols])
        tifffile = _optional("tifffile")
        return np.array(_as_stack(tifffile.memmap(self.path, mode="r"))
                        [frames, rows, cols])


@dataclasses.dataclass(frozen=True)
class _FrameFilesSource:
    paths: tuple
    shape: tuple = ()
    dtype: object = None

    def read(self, frames, rows, cols):
        if isinstance(frames, (int, np.integer)):
            return _read_frame(self.paths[frames])[rows, cols]
        return np.stack([_read_frame(path)[rows, cols]
                         for path in self.paths[frames]])


def _read_frame(path):
    if path.lower().endswith(_TIFF):
        return _gray(_optional("tifffile").imread(path), path)
    return _gray(_optional("imageio.v3").imread(path), path)


def _as_stack(array):
    """A single 2-D image is a stack of one frame."""
    return array[np.newaxis] if array.ndim == 2 else array


def _open_zarr(path, dataset):
    zarr = _optional("zarr")
    node = zarr.open(path, mode="r")
    return node if dataset is None else node[dataset]


# -------------------------------------------------------------- the stack
@dataclasses.dataclass(frozen=True)
class ImageStack:
    """A lazily read image stack ``(m, H, W)``, as :func:`read_images` returns.

    Indexing reads only the requested frames from the file and returns a
    NumPy array in `dtype`, cropped and scaled; ``numpy.asarray(stack)``
    reads them all.  An integer index gives one frame ``(H, W)``, a slice
    a stack; further indices apply to the rows and columns of the result.

    Parameters
    ----------
    source : object
        Where the raw data lives (built by :func:`read_images`).
    frames : range
        The raw frame numbers of the stack, in order.
    rows, cols : range
        The crop window on the raw frames.
    dtype : numpy.dtype
        Type of the returned arrays.
    offset, span : float or None
        Scaling ``(raw - offset) / span``; None for none.
    celsius : bool
        The raw values are °C, converted with
        :func:`~dmdctrl.celsius_to_scaled`.

    Attributes
    ----------
    shape : tuple of int
        ``(m, H, W)`` after frame selection and crop.
    ndim : int
        3.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "run.npy")
    ...     _ = dc.write_images(path, np.arange(24.0).reshape(4, 2, 3))
    ...     stack = dc.read_images(path, frames=slice(1, None, 2))
    ...     stack.shape, stack[1].tolist()
    ((2, 2, 3), [[18.0, 19.0, 20.0], [21.0, 22.0, 23.0]])
    """

    source: object
    frames: range
    rows: range
    cols: range
    dtype: object = np.float32
    offset: float = None
    span: float = None
    celsius: bool = False

    @property
    def shape(self):
        """``(m, H, W)`` after frame selection and crop."""
        return (len(self.frames), len(self.rows), len(self.cols))

    @property
    def ndim(self):
        """3: frames, rows, columns."""
        return 3

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, key):
        rest = ()
        if isinstance(key, tuple):
            key, rest = (key[0], key[1:]) if key else (slice(None), ())
        rows, cols, rest = self._window(rest)
        if isinstance(key, (int, np.integer)):
            raw = self.source.read(self.frames[key], _as_slice(rows),
                                   _as_slice(cols))
        elif isinstance(key, slice):
            raw = self._read_range(self.frames[key], rows, cols)
        else:
            raise TypeError(f"an ImageStack is indexed by an int or a slice "
                            f"of frames, got {type(key).__name__}")
        images = self._convert(raw)
        if not rest:
            return images
        return images[rest] if images.ndim == 2 else images[(slice(None),) + rest]

    def _window(self, rest):
        """Rows and columns of the file that `rest` selects, and what is left.

        Row and column slices (increasing, non-empty) are read from the file
        only, so a block of pixels costs its own bytes (:meth:`to_dask`);
        other indices apply to the frames read.
        """
        if len(rest) <= 2 and all(isinstance(index, slice) for index in rest):
            spans = [self.rows, self.cols]
            for axis, index in enumerate(rest):
                spans[axis] = spans[axis][index]
            if all(len(span) > 0 and span.step > 0 for span in spans):
                return spans[0], spans[1], ()
        return self.rows, self.cols, rest

    def _read_range(self, frames, rows, cols):
        if len(frames) == 0:
            return np.empty((0, len(rows), len(cols)), self.source.dtype)
        # h5py and zarr take increasing steps only: read forwards, then flip.
        forwards = frames if frames.step > 0 else frames[::-1]
        raw = self.source.read(_as_slice(forwards), _as_slice(rows),
                               _as_slice(cols))
        return raw if frames.step > 0 else raw[::-1]

    def to_dask(self, chunks=None):
        """The stack as a ``dask.array`` whose blocks are read on demand.

        Each block reads only its frames, rows and columns from the file
        (one task per block; the stack pickles, so this works on a
        ``dask.distributed`` cluster too).  :func:`~dmdctrl.fit_dmdc` calls
        this for an :class:`ImageStack` and fits it out of core.

        Parameters
        ----------
        chunks : tuple or str, optional
            Dask chunks of ``(m, H, W)``.  Default: every frame and whole
            rows, about 64 MiB of float64 per block (bands of rows; the
            out-of-core fit needs blocks of pixels over all frames).  Align
            them with the file's own chunks where it has any.

        Returns
        -------
        dask.array.Array
            Shape :attr:`shape`, dtype `dtype`.

        Raises
        ------
        ImportError
            dask is not installed (``pip install dmdctrl[dask]``).

        Examples
        --------
        >>> import os, tempfile
        >>> import numpy as np
        >>> import dmdctrl as dc
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     path = dc.write_images(os.path.join(folder, "run.zarr"),
        ...                            np.arange(48.0).reshape(3, 4, 4))
        ...     lazy = dc.read_images(path).to_dask(chunks=(3, 2, 4))
        ...     lazy.chunks, float(lazy[:, 2:, :].sum().compute())
        (((3,), (2, 2), (4,)), 660.0)
        """
        try:
            import dask.array as da
        except ImportError as error:
            raise ImportError("ImageStack.to_dask needs dask: pip install "
                              "dmdctrl[dask]") from error
        m, height, width = self.shape
        if chunks is None:
            row_bytes = m * width * np.dtype(np.float64).itemsize
            chunks = (m, max(1, _BLOCK_BYTES // row_bytes), width)
        dtype = np.dtype(self.dtype)
        return da.from_array(self, chunks=chunks, asarray=True, lock=False,
                             fancy=False, meta=np.empty((0, 0, 0), dtype))

    def _convert(self, raw):
        if self.celsius:
            from .units import celsius_to_scaled

            return celsius_to_scaled(raw).astype(self.dtype, copy=False)
        images = np.asarray(raw).astype(self.dtype, copy=False)
        if self.offset is not None:
            images = (images - images.dtype.type(self.offset)) / images.dtype.type(
                self.span)
        return images

    def __array__(self, dtype=None, copy=None):
        if copy is False:
            raise ValueError("an ImageStack is read from its file: "
                             "numpy.asarray(stack, copy=False) cannot avoid a copy")
        images = self[:]
        return images if dtype is None else images.astype(dtype, copy=False)

    def __iter__(self):
        return (self[k] for k in range(len(self)))


def _as_slice(span):
    """The slice that selects the non-empty, increasing range `span`."""
    return slice(span.start, span.start + len(span) * span.step, span.step)


# ------------------------------------------------------------------ reading
def read_images(path_or_pattern, *, dataset=None, crop=None, frames=None,
                dtype=np.float32, scale=None, celsius=False):
    """Open an image stack ``(m, H, W)`` stored in a file, folder or pattern.

    Parameters
    ----------
    path_or_pattern : str or path-like
        A TIFF stack (``.tif``/``.tiff``), an HDF5 file (``.h5``,
        ``.hdf5``), a zarr store (``.zarr`` or any directory holding
        ``zarr.json``/``.zarray``), a ``.npy`` file, a video (``.mp4``,
        ``.avi``, ...; needs imageio's ffmpeg plugin), a folder of TIFF or
        PNG frames, or a glob pattern of them (``"run/frame_*.png"``).
        Frame files are taken in sorted name order; colour frames become
        BT.601 luma.
    dataset : str, optional
        Name of the array in an HDF5 file or zarr group.  Needed only when
        the file holds more than one 3-D array.
    crop : (slice, slice) or ((int, int), (int, int)), optional
        Camera window ``(rows, cols)`` on each frame.
    frames : slice, (int, int) or (int, int, int), optional
        Frame range ``start, stop[, step]`` (Python slice rules; None for
        an open end).
    dtype : numpy dtype, optional
        Type of the returned images (default float32).
    scale : (float, float), optional
        ``(offset, span)``: images become ``(raw - offset) / span``.
    celsius : bool, optional
        The raw values are °C: convert them with
        :func:`~dmdctrl.celsius_to_scaled`.  Excludes `scale`.

    Returns
    -------
    ImageStack
        Reads only the frames indexed; ``numpy.asarray`` reads all.

    Raises
    ------
    ValueError
        A path that does not exist or has an unknown format, an unknown or
        ambiguous `dataset` (the message lists the arrays), bad `crop`,
        `frames` or `scale`.
    ImportError
        The format's reader is not installed (``pip install dmdctrl[io]``).

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> images = 20.0 + np.arange(60.0).reshape(5, 3, 4)   # raw, e.g. counts
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "run.h5")
    ...     _ = dc.write_images(path, images)
    ...     stack = dc.read_images(path, crop=(slice(1, 3), slice(0, 2)),
    ...                            frames=(0, 5, 2), scale=(20.0, 2.0))
    ...     stack.shape, float(stack[0, 0, 0])
    ((3, 2, 2), 2.0)
    """
    dtype = np.dtype(dtype)
    if dtype.kind not in "fc":
        raise TypeError(f"dtype must be a floating-point type, got {dtype}")
    offset, span = _scaling(scale, celsius)
    source = _open_source(path_or_pattern, dataset)
    m, height, width = source.shape
    rows, cols = _crop_window(crop, height, width)
    selected = range(m)[_frame_slice(frames)]
    if len(selected) == 0:
        raise ValueError(f"frames {frames!r} selects no frame of the "
                         f"{m} in {os.fspath(path_or_pattern)!r}")
    return ImageStack(source, selected, rows, cols, dtype, offset, span,
                      bool(celsius))


def _scaling(scale, celsius):
    if not isinstance(celsius, (bool, np.bool_)):
        raise TypeError(f"celsius must be True or False, got {celsius!r}")
    if scale is None:
        return None, None
    if celsius:
        raise ValueError("give scale or celsius=True, not both")
    try:
        offset, span = (float(value) for value in scale)
    except (TypeError, ValueError):
        raise ValueError(f"scale must be (offset, span), got {scale!r}") from None
    if not (np.isfinite(offset) and np.isfinite(span) and span != 0):
        raise ValueError(f"scale must be finite with span != 0, got {scale!r}")
    return offset, span


def _frame_slice(frames):
    if frames is None:
        return slice(None)
    if isinstance(frames, slice):
        return frames
    try:
        if isinstance(frames, (str, bytes)) or len(frames) not in (2, 3):
            raise ValueError
        return slice(*(None if value is None else int(value) for value in frames))
    except (TypeError, ValueError):
        raise ValueError(f"frames must be a slice, (start, stop) or (start, "
                         f"stop, step), got {frames!r}") from None


def _crop_window(crop, height, width):
    if crop is None:
        return range(height), range(width)
    try:
        row_window, col_window = crop
        windows = [window if isinstance(window, slice) else slice(*window)
                   for window in (row_window, col_window)]
    except (TypeError, ValueError):
        raise ValueError(f"crop must be (rows, cols) as slices or (start, stop) "
                         f"pairs, got {crop!r}") from None
    spans = [range(size)[window] for size, window in zip((height, width), windows)]
    if any(len(span) == 0 or span.step < 0 for span in spans):
        raise ValueError(f"crop {crop!r} selects no pixel (or runs backwards) "
                         f"on frames of {height} x {width}")
    return tuple(spans)


def _open_source(path_or_pattern, dataset):
    """The raw source behind `path_or_pattern`, dispatched on its format."""
    text = os.fspath(path_or_pattern)
    lower = text.lower()
    if os.path.isdir(text) and not _is_zarr(text):
        return _frame_files(sorted(glob.glob(os.path.join(text, "*"))), text)
    if not os.path.exists(text):
        if glob.has_magic(text):
            return _frame_files(sorted(glob.glob(text)), text)
        raise ValueError(f"path_or_pattern {text!r} does not exist")
    if _is_zarr(text):
        return _container_source("zarr", text, dataset)
    if lower.endswith(_HDF5):
        return _container_source("hdf5", text, dataset)
    if lower.endswith(".npy"):
        array = np.load(text, mmap_mode="r")
        _check_stack(array.shape, text)
        return _ArraySource("npy", text, None, _stack_shape(array.shape),
                            array.dtype)
    if lower.endswith(_TIFF):
        return _tiff_source(text)
    if lower.endswith(_VIDEO):
        return _video_source(text)
    if lower.endswith(".png"):
        return _frame_files([text], text)
    raise ValueError(f"path_or_pattern {text!r}: unknown image format (TIFF, "
                     "PNG, HDF5, zarr, .npy, video)")


def _is_zarr(path):
    return path.lower().rstrip("/").endswith(".zarr") or any(
        os.path.exists(os.path.join(path, name))
        for name in ("zarr.json", ".zarray", ".zgroup"))


def _check_stack(shape, path):
    if len(shape) not in (2, 3):
        raise ValueError(f"path_or_pattern {path!r} holds an array of shape "
                         f"{shape}, not an image stack (m, H, W)")


def _stack_shape(shape):
    return tuple(shape) if len(shape) == 3 else (1,) + tuple(shape)


def _container_source(kind, path, dataset):
    """An HDF5 file or zarr store: pick the array named `dataset` or the only stack."""
    arrays = _hdf5_arrays(path) if kind == "hdf5" else _zarr_arrays(path)
    if dataset is None:
        stacks = [name for name, (shape, _) in arrays.items() if len(shape) == 3]
        if len(arrays) == 1:
            stacks = list(arrays)
        if len(stacks) != 1:
            raise ValueError(f"dataset: {path!r} holds {len(stacks)} image "
                             f"stacks; name one of {sorted(arrays)} with dataset=")
        dataset = stacks[0]
    if dataset not in arrays:
        raise ValueError(f"dataset {dataset!r} is not in {path!r}; it holds "
                         f"{sorted(arrays)}")
    shape, dtype = arrays[dataset]
    _check_stack(shape, f"{path}:{dataset}")
    if len(shape) == 2:
        raise ValueError(f"dataset {dataset!r} in {path!r} has shape {shape}: "
                         "a single image; store it as (1, H, W)")
    # '' is a zarr store that is itself one array.
    return _ArraySource(kind, path, dataset or None, tuple(shape), dtype)


def _hdf5_arrays(path):
    h5py = _optional("h5py")
    arrays = {}

    def collect(name, node):
        if isinstance(node, h5py.Dataset):
            arrays[name] = (node.shape, node.dtype)

    with h5py.File(path, "r") as handle:
        handle.visititems(collect)
    return arrays


def _zarr_arrays(path):
    zarr = _optional("zarr")
    node = zarr.open(path, mode="r")
    if isinstance(node, zarr.Array):
        return {"": (node.shape, node.dtype)}
    return {name: (array.shape, array.dtype)
            for name, array in node.arrays()}


def _tiff_source(path):
    tifffile = _optional("tifffile")
    try:
        # Uncompressed, contiguous stacks map straight from the file.
        shape = _as_stack(tifffile.memmap(path, mode="r")).shape
        kind = "tiff"
        array = None
    except ValueError:
        array = _as_stack(tifffile.imread(path))
        shape, kind = array.shape, "memory"
    _check_stack(shape, path)
    dtype = tifffile.TiffFile(path).pages[0].dtype if array is None else array.dtype
    return _ArraySource(kind, path, None, tuple(shape), dtype, array)


def _video_source(path):
    imageio = _optional("imageio.v3")
    try:
        frames = imageio.imread(path, plugin="FFMPEG")
    except (ImportError, ModuleNotFoundError) as error:
        raise ImportError(f"reading the video {path!r} needs imageio's ffmpeg "
                          "plugin: pip install imageio[ffmpeg]") from error
    array = np.stack([_gray(frame, path) for frame in frames])
    return _ArraySource("memory", path, None, array.shape, array.dtype, array)


def _frame_files(paths, where):
    paths = tuple(path for path in paths if path.lower().endswith(_FRAME_FILES))
    if not paths:
        raise ValueError(f"path_or_pattern {where!r} holds no TIFF or PNG frames")
    first = _read_frame(paths[0])
    return _FrameFilesSource(paths, (len(paths),) + first.shape, first.dtype)


# ------------------------------------------------------------------ writing
def write_images(path, images, *, dataset="images", chunks="rows"):
    """Write an image stack ``(m, H, W)`` to a file chosen by its extension.

    ``.zarr`` (a zarr store), ``.h5``/``.hdf5`` (both chunked as `chunks`
    says),
    ``.tif``/``.tiff`` (one multi-page, uncompressed TIFF, so
    :func:`read_images` maps it lazily) or ``.npy``.  Files are written
    under a temporary name and renamed over `path` in one step
    (:mod:`dmdctrl._files`); a zarr store is built in a temporary sibling
    directory and renamed into place, and an existing store is never
    overwritten.

    Parameters
    ----------
    path : str or path-like
        Target; its extension chooses the format.
    images : array_like, shape (m, H, W)
        The stack (an :class:`ImageStack` too); written in its own dtype.
    dataset : str, optional
        Name of the array in a zarr or HDF5 file (default ``'images'``).
    chunks : {'rows', 'frames'} or tuple of 3 ints, optional
        Chunks of a zarr or HDF5 file.  'rows' (default, for stores meant
        for fitting): bands of whole image rows, the bands of
        :meth:`ImageStack.to_dask`'s default blocks (which an out-of-core
        :func:`~dmdctrl.fit_dmdc` reads), so each pass of the fit reads
        each chunk once; along time about 8 MB per chunk.  'frames':
        whole frames, about 8 MB per chunk in zarr and one frame per chunk
        in HDF5 (the layout before this option; cheapest for reading a few
        frames, but an out-of-core fit then reads every chunk once per band
        of rows).  A tuple ``(frames, rows, columns)`` is used as given
        (clipped to the shape).  TIFF and ``.npy`` files are contiguous:
        only the default is accepted there.

    Returns
    -------
    pathlib.Path
        `path`.

    Raises
    ------
    ValueError
        Not a non-empty ``(m, H, W)`` stack, a bad `dataset` or `chunks`,
        or an unknown extension.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> images = np.random.default_rng(0).random((3, 4, 5), dtype=np.float32)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = dc.write_images(os.path.join(folder, "run.zarr"), images)
    ...     bool(np.array_equal(dc.read_images(path)[:], images))
    True
    """
    images = np.asarray(images)
    if images.ndim != 3 or 0 in images.shape:
        raise ValueError(f"images must be a non-empty stack (m, H, W), got "
                         f"shape {images.shape}")
    if not isinstance(dataset, str) or not dataset or dataset.startswith("/"):
        raise ValueError(f"dataset must be a non-empty relative name, got {dataset!r}")
    text = os.fspath(path)
    lower = text.lower().rstrip("/")
    if lower.endswith(".zarr"):
        return _write_zarr(text, images, dataset,
                           _chunk_shape(images.shape, images.dtype, chunks))
    if lower.endswith(_HDF5):
        h5py = _optional("h5py")
        shape = _chunk_shape(images.shape, images.dtype, chunks, hdf5=True)

        def write(handle):
            with h5py.File(handle, "w") as h5:
                h5.create_dataset(dataset, data=images, chunks=shape)
    elif (lower.endswith(_TIFF) or lower.endswith(".npy")) and not (
            isinstance(chunks, str) and chunks == "rows"):
        raise ValueError(f"chunks: {text!r} is written contiguously (TIFF and "
                         f".npy files have no chunks); leave chunks='rows', "
                         f"got {chunks!r}")
    elif lower.endswith(_TIFF):
        tifffile = _optional("tifffile")

        def write(handle):
            # tifffile wants a named file; the atomic writer's is an fd, so
            # the TIFF is encoded in memory first (one more copy of the data).
            buffer = io.BytesIO()
            tifffile.imwrite(buffer, images, contiguous=True)
            handle.write(buffer.getbuffer())
    elif lower.endswith(".npy"):
        def write(handle):
            np.save(handle, images, allow_pickle=False)
    else:
        raise ValueError(f"path {text!r}: unknown extension; use .zarr, .h5, "
                         ".hdf5, .tif, .tiff or .npy")
    return write_file_atomically(text, write)


#: Bytes per chunk along time of a written zarr/HDF5 store (about 8 MB).
_CHUNK_BYTES = 8_000_000


def _chunk_shape(shape, dtype, chunks, hdf5=False):
    """The chunk shape of a written ``(m, H, W)`` stack (:func:`write_images`)."""
    m, height, width = shape
    itemsize = np.dtype(dtype).itemsize
    if isinstance(chunks, str) and chunks == "frames":
        if hdf5:
            return (1, height, width)
        frames = max(1, min(m, _CHUNK_BYTES // max(1, height * width * itemsize)))
        return (frames, height, width)
    if isinstance(chunks, str) and chunks == "rows":
        # to_dask's default band: every frame, ~64 MiB of float64 per block
        rows = min(height, max(1, _BLOCK_BYTES // (m * width * 8)))
        frames = max(1, min(m, _CHUNK_BYTES // (rows * width * itemsize)))
        return (frames, rows, width)
    if (isinstance(chunks, tuple) and len(chunks) == 3 and all(
            isinstance(c, numbers.Integral) and not isinstance(c, bool)
            and c >= 1 for c in chunks)):
        return tuple(int(min(c, size)) for c, size in zip(chunks, shape))
    raise ValueError(f"chunks must be 'rows', 'frames' or a tuple of 3 "
                     f"positive ints (frames, rows, columns), got {chunks!r}")


def _write_zarr(path, images, dataset, chunks):
    return _zarr_store(path, images.shape, images.dtype, dataset,
                       lambda array: array.__setitem__(Ellipsis, images),
                       chunks)


def _zarr_store(path, shape, dtype, dataset, fill, chunks=None):
    """A new zarr store at `path` with one array, written by ``fill(array)``.

    `chunks`: the chunk shape (default: whole frames, about 8 MB a chunk).
    """
    zarr = _optional("zarr")
    target = pathlib.Path(os.path.abspath(path))
    if os.path.lexists(target):
        raise FileExistsError(f"path {str(target)!r} exists; zarr stores are "
                              "not replaced: remove it or choose a new name")
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.partial-")
    try:
        group = zarr.open_group(staging, mode="w")
        if chunks is None:
            # whole frames: the frame ranges write_simulation writes
            chunks = _chunk_shape(shape, dtype, "frames")
        # create_array is zarr 3's name, create_dataset zarr 2's.
        create = getattr(group, "create_array", None) or group.create_dataset
        fill(create(dataset, shape=shape, dtype=dtype, chunks=chunks))
        os.rename(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return pathlib.Path(path)


def write_simulation(path, plant, u, *, x0=None, chunk_steps=256,
                     dtype=np.float32, dataset="images"):
    """Simulate `plant` under `u` and stream its camera frames to a file.

    :meth:`~dmdctrl.HeatPlant2D.simulate` returns every full-grid field
    (9.7 GB for a 65,536-pixel window over 4,000 steps); this runs it
    `chunk_steps` steps at a time, continuing from the last state, and
    writes only the camera window (:meth:`~dmdctrl.HeatPlant2D.observe`)
    of each chunk, so memory stays at one chunk of fields.  The frames
    equal ``plant.observe(plant.simulate(u, x0))`` to round-off (each chunk
    restarts from its state vector; in `dtype`).

    Parameters
    ----------
    path : str or path-like
        A new ``.zarr`` store or an ``.h5``/``.hdf5`` file (written
        atomically, as :func:`write_images` does).
    plant : HeatPlant2D
        The plant.
    u : array_like, shape (q, T)
        Heater inputs.
    x0 : array_like, optional
        Initial field or state, as for :meth:`~dmdctrl.HeatPlant2D.simulate`.
    chunk_steps : int, optional
        Steps simulated per chunk (default 256).
    dtype : numpy dtype, optional
        Stored type of the frames (default float32).
    dataset : str, optional
        Name of the array in the file (default ``'images'``).

    Returns
    -------
    pathlib.Path
        `path`, holding ``T + 1`` frames ``(T + 1, H, W)``.

    Raises
    ------
    ValueError
        Bad `u`, `x0` or `chunk_steps`, or an extension other than zarr or
        HDF5.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> import dmdctrl as dc
    >>> plant = dc.HeatPlant2D(grid_shape=12, heater_positions=[[3, 3], [7, 8]],
    ...                        window=((1, 11), (1, 11)))
    >>> u = dc.random_steps(2, 50, hold=10, seed=0)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = dc.write_simulation(os.path.join(folder, "run.zarr"), plant,
    ...                                u, chunk_steps=16)
    ...     frames = dc.read_images(path, dtype=np.float64)[:]
    >>> frames.shape
    (51, 10, 10)
    >>> bool(np.allclose(frames, plant.observe(plant.simulate(u)), atol=1e-6))
    True
    """
    from ._validation import integer_argument

    chunk_steps = integer_argument(chunk_steps, "chunk_steps", minimum=1)
    u = plant._check_inputs(u)
    state = plant._initial_state(x0)
    window = plant.observe(np.zeros(plant.grid_shape))
    shape = (u.shape[1] + 1,) + window.shape
    dtype = np.dtype(dtype)

    def fill(array):
        nonlocal state
        start = 0
        array[0] = plant.observe(plant.state_to_grid(state)).astype(dtype)
        while start < u.shape[1]:
            stop = min(start + chunk_steps, u.shape[1])
            fields = plant.simulate(u[:, start:stop], x0=state)
            array[start + 1:stop + 1] = plant.observe(fields[1:]).astype(dtype)
            state = plant.grid_to_state(fields[-1])
            start = stop

    text = os.fspath(path)
    lower = text.lower().rstrip("/")
    if lower.endswith(".zarr"):
        return _zarr_store(text, shape, dtype, dataset, fill)
    if lower.endswith(_HDF5):
        h5py = _optional("h5py")

        def write(handle):
            with h5py.File(handle, "w") as h5:
                fill(h5.create_dataset(dataset, shape=shape, dtype=dtype,
                                       chunks=(1,) + shape[1:]))
        return write_file_atomically(text, write)
    raise ValueError(f"path {text!r}: write_simulation writes .zarr, .h5 or "
                     ".hdf5 files")


def read_inputs(path):
    """Read heater commands ``(q, T)`` from a ``.npy`` or ``.csv`` file.

    A ``.npy`` array is ``(q, T)`` already (time along the last axis; a 1-D
    array is one input).  A CSV file is the usual table, one row per time
    step and one column per heater, so it is **transposed**: ``T`` rows of
    ``q`` values give ``(q, T)``.  A first line that is not numeric (a
    header) and lines starting with ``#`` are skipped.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    numpy.ndarray, shape (q, T)
        float64 commands.

    Examples
    --------
    >>> import os, tempfile
    >>> import dmdctrl as dc
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "u.csv")
    ...     with open(path, "w") as handle:
    ...         _ = handle.write("heater1,heater2\\n0.1,0.2\\n0.3,0.4\\n0.5,0.6\\n")
    ...     dc.read_inputs(path).tolist()
    [[0.1, 0.3, 0.5], [0.2, 0.4, 0.6]]
    """
    text = os.fspath(path)
    if not os.path.isfile(text):
        raise ValueError(f"path {text!r} is not a file")
    lower = text.lower()
    if lower.endswith(".npy"):
        inputs = np.load(text, allow_pickle=False)
    elif lower.endswith(".csv"):
        inputs = _read_csv(text).T
    else:
        raise ValueError(f"path {text!r}: inputs are read from .npy or .csv")
    if inputs.dtype.kind not in "biuf":
        raise ValueError(f"path {text!r} holds {inputs.dtype} values, not numbers")
    inputs = np.atleast_2d(np.asarray(inputs, dtype=float))
    if inputs.ndim != 2 or inputs.size == 0 or not np.isfinite(inputs).all():
        raise ValueError(f"path {text!r}: inputs must be a finite, non-empty "
                         f"(q, T) array, got shape {inputs.shape}")
    return inputs


def _read_csv(path):
    with open(path, encoding="utf-8") as handle:
        lines = [line for line in handle
                 if line.strip() and not line.lstrip().startswith("#")]
    try:
        [float(value) for value in lines[0].split(",")] if lines else None
    except ValueError:
        lines = lines[1:]
    try:
        return np.loadtxt(lines, delimiter=",", ndmin=2)
    except ValueError as error:
        raise ValueError(f"path {path!r}: not a numeric CSV table ({error})") from None
