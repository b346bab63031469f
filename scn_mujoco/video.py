"""H.264 mp4 output: RGB frames piped to ffmpeg in a separate process, then read back.

ffmpeg is imageio-ffmpeg's binary (there is no system ffmpeg). Encoder settings: libx264,
preset :data:`DEFAULT_PRESET` (``ultrafast``) with :data:`X264_PARAMS` (one encoding thread),
CRF :data:`DEFAULT_CRF` (15, what imageio's ``quality=7`` gave before), ``yuv420p`` and the
index at the front of the file (``+faststart``) so that every player, browsers included, opens
it. On our top-down scenes (a still floor, small moving discs and lines) ``ultrafast`` takes
~40 % less encoding CPU than the tuned ``veryfast`` used before, for files ~3x larger (still
under 100 kB a second of 640x480 video at 25 frames/s); ``superfast`` saves nothing over the
tuned ``veryfast``. ``ultrafast`` turns off CABAC, B-frames and the deblocking filter: the
stream is Constrained Baseline H.264, the profile every decoder supports.

Render and encode overlap: the pipe to ffmpeg is enlarged to hold whole frames (Linux
``F_SETPIPE_SZ``, up to ``/proc/sys/fs/pipe-max-size``), so writing a frame returns as soon as it
is in the pipe and the next frame renders while ffmpeg converts and encodes the last one.
Frames may arrive bottom row first, as OpenGL stores them (``bottom_up=True``): ffmpeg's
``vflip`` filter turns them upright for free (it negates the row stride), which spares the
renderer a copy of every frame.
A finished file is re-opened and its frames counted from its index (:func:`verify_video`,
:func:`mp4_frame_count`) before the caller renames it into place.
"""

from __future__ import annotations

import mmap
import os
import re
import struct
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

import numpy as np

from scn_mujoco.errors import RenderError

#: x264 preset (speed / compression trade-off) and constant-rate factor (quality, lower = better).
DEFAULT_PRESET = "ultrafast"
DEFAULT_CRF = 15
#: x264 options on top of the preset: one encoding thread (x264's frame threads cost ~10 % more
#: CPU in all, and the renderer already keeps the other core busy).
X264_PARAMS = "threads=1"
#: Seconds ffmpeg may take to finish the file after its input ends.
FINISH_TIMEOUT_S = 120.0

_F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux), also where Python's fcntl lacks the name


def first_line(exc: BaseException) -> str:
    """``Type: first line of the message`` of an exception."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def free_space_hint(path: Path) -> str:
    """ " (only N free on FOLDER: disk full?)" when the folder of ``path`` is nearly full,
    else ""."""
    from scn_mujoco.validation import free_disk_bytes, human_bytes

    try:
        free = free_disk_bytes(path.parent)
    except OSError:
        return ""
    return f" (only {human_bytes(free)} free on {path.parent}: disk full?)" if free < 2**24 else ""


def _grow_pipe(pipe: object, size: int) -> int:
    """Enlarge a pipe's kernel buffer towards ``size`` bytes; returns its new size (0: unknown)."""
    try:
        import fcntl

        limit = int(Path("/proc/sys/fs/pipe-max-size").read_text())
        return fcntl.fcntl(pipe.fileno(), _F_SETPIPE_SZ, min(size, limit))  # type: ignore[attr-defined]
    except (OSError, ValueError, ImportError, AttributeError):
        return 0


def _ffmpeg_message(text: str) -> str:
    """The last line ffmpeg wrote, without its ``[muxer @ 0x...]`` prefix."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines:
        return ""
    return re.sub(r"^\[[^\]]*\]\s*", "", lines[-1])


class H264Writer:
    """Writes RGB frames to an H.264 mp4 through an ffmpeg process (use as a context manager).

    Args:
        path: the file ffmpeg writes (the caller's temporary name).
        size: (width, height) [px], both even (yuv420p).
        fps: frames per second of the video.
        name: the path to name in error messages (the final one; default ``path``).
        preset, crf, x264_params: x264 settings (see :data:`DEFAULT_PRESET`,
            :data:`DEFAULT_CRF`, :data:`X264_PARAMS`; "" for none).
        bottom_up: frames come bottom row first (OpenGL's order); ffmpeg flips them.

    Raises:
        RenderError: ffmpeg cannot be started, or fails while writing (the message names
            ``name`` and ffmpeg's last line).
    """

    def __init__(self, path: str | Path, size: tuple[int, int], fps: float, *,
                 name: str | Path | None = None, preset: str = DEFAULT_PRESET,
                 crf: int = DEFAULT_CRF, x264_params: str = X264_PARAMS,
                 bottom_up: bool = False) -> None:
        import imageio_ffmpeg

        w, h = (int(v) for v in size)
        if w <= 0 or h <= 0 or w % 2 or h % 2:
            raise RenderError(f"an H.264 frame size must be even and positive, got {w}x{h}")
        self.size = (w, h)
        self.name = Path(name if name is not None else path)
        self.frames = 0
        self._shape = (h, w, 3)
        self._done = False
        self._said = ""
        cmd = [
            imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{float(fps):.6g}",
            "-i", "pipe:0", "-an", *(["-vf", "vflip"] if bottom_up else []),
            "-c:v", "libx264", "-preset", preset, "-crf", str(int(crf)), "-pix_fmt", "yuv420p",
            *(["-x264-params", x264_params] if x264_params else []),
            "-movflags", "+faststart", "-f", "mp4", str(path),
        ]
        self._err = tempfile.TemporaryFile()
        try:
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                          stderr=self._err)
        except OSError as exc:
            self._err.close()
            raise RenderError(f"cannot write video {self.name}: cannot start ffmpeg"
                              f" ({first_line(exc)})") from None
        #: Kernel buffer of the pipe to ffmpeg [bytes] (0: not known).
        self.pipe_bytes = _grow_pipe(self._proc.stdin, 2 * w * h * 3)

    def _failure(self, what: str) -> RenderError:
        self.abort()
        said = self._said
        detail = f"ffmpeg: {said}" if said else what
        return RenderError(f"cannot write video {self.name}: {detail}{free_space_hint(self.name)}")

    def write(self, frame: np.ndarray) -> None:
        """Send one frame, uint8 (height, width, 3) RGB (bottom row first if the writer was made
        with ``bottom_up``); blocks only while the pipe is full."""
        if frame.shape != self._shape or frame.dtype != np.uint8:
            raise RenderError(f"a frame must be uint8 of shape {self._shape}, got"
                              f" {frame.dtype} {frame.shape}")
        try:
            self._proc.stdin.write(memoryview(np.ascontiguousarray(frame)).cast("B"))
        except OSError as exc:  # BrokenPipeError: ffmpeg ended early (full disk, ...)
            raise self._failure(first_line(exc)) from None
        self.frames += 1

    def close(self) -> None:
        """End the input and wait for ffmpeg to finish the file; raises RenderError if it failed."""
        if self._done:
            return
        try:
            self._proc.stdin.close()
            code = self._proc.wait(timeout=FINISH_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise self._failure(first_line(exc)) from None
        if code != 0:
            raise self._failure(f"ffmpeg exited with code {code}")
        self._done = True
        self._err.close()

    def abort(self) -> None:
        """Stop ffmpeg without finishing the file (after an error); idempotent."""
        if self._done:
            return
        self._done = True
        if self._proc.returncode is None:
            self._proc.kill()
            self._proc.wait()
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        self._err.seek(0)
        self._said = _ffmpeg_message(self._err.read().decode("utf-8", "replace"))
        self._err.close()

    def __enter__(self) -> H264Writer:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def _boxes(buf: mmap.mmap, start: int, end: int) -> Iterator[tuple[bytes, int, int]]:
    """The ISO-BMFF boxes tiling ``buf[start:end]``: (type, payload start, box end) each.

    Raises:
        ValueError: a box header or body runs past ``end`` (a truncated file).
    """
    pos = start
    while pos < end:
        if end - pos < 8:
            raise ValueError(f"a truncated box header at byte {pos}")
        size, kind = struct.unpack_from(">I4s", buf, pos)
        head = 8
        if size == 1:  # 64-bit size follows
            if end - pos < 16:
                raise ValueError(f"a truncated box header at byte {pos}")
            size, head = struct.unpack_from(">Q", buf, pos + 8)[0], 16
        elif size == 0:  # to the end
            size = end - pos
        if size < head or pos + size > end:
            raise ValueError(f"box {kind.decode('latin-1')!r} at byte {pos} runs past the end")
        yield kind, pos + head, pos + size
        pos += size


def _child(buf: mmap.mmap, start: int, end: int, kind: bytes) -> tuple[int, int]:
    for k, a, b in _boxes(buf, start, end):
        if k == kind:
            return a, b
    raise ValueError(f"no {kind.decode()} box")


def mp4_frame_count(path: str | Path) -> int:
    """Frames of the video track of an mp4, read from its index; checks the file is complete.

    The file's top-level boxes must tile it exactly, with an ``mdat`` (the frames) and a
    ``moov`` (the index) box; the count is the video track's ``stsz`` sample count, and every
    chunk offset of its ``stco``/``co64`` table must point inside the ``mdat`` box. A file cut
    short by a full disk fails one of these. No decoding and no extra process.

    Raises:
        ValueError: the file is not a complete mp4 with a video track.
        OSError: it cannot be read.
    """
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise ValueError("the file is empty")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            top = {k: (a, b) for k, a, b in _boxes(buf, 0, size)}
            if b"mdat" not in top or b"moov" not in top:
                raise ValueError("no mdat (frames) or moov (index) box: the file is cut short")
            mdat_start, mdat_end = top[b"mdat"]
            for kind, a, b in _boxes(buf, *top[b"moov"]):
                if kind != b"trak":
                    continue
                mdia = _child(buf, a, b, b"mdia")
                hdlr, _ = _child(buf, *mdia, b"hdlr")
                if bytes(buf[hdlr + 8 : hdlr + 12]) != b"vide":
                    continue
                stbl = _child(buf, *_child(buf, *mdia, b"minf"), b"stbl")
                stsz, _ = _child(buf, *stbl, b"stsz")
                (count,) = struct.unpack_from(">I", buf, stsz + 8)
                table = {k: (x, y) for k, x, y in _boxes(buf, *stbl)}
                if b"stco" in table:
                    x, y = table[b"stco"]
                    n = struct.unpack_from(">I", buf, x + 4)[0]
                    offsets = struct.unpack_from(f">{n}I", buf, x + 8) if n else ()
                elif b"co64" in table:
                    x, y = table[b"co64"]
                    n = struct.unpack_from(">I", buf, x + 4)[0]
                    offsets = struct.unpack_from(f">{n}Q", buf, x + 8) if n else ()
                else:
                    raise ValueError("no chunk offset table")
                if any(not mdat_start <= o < mdat_end for o in offsets):
                    raise ValueError("a chunk of frames lies outside the mdat box")
                return int(count)
            raise ValueError("no video track")


def verify_video(tmp: Path, path: Path, frames: int) -> None:
    """Re-open the finished temporary mp4 and check its frame count before it is renamed.

    A full disk can end an mp4 without its index ("moov atom not found"): ffmpeg does not
    always report it, so the file is read back (:func:`mp4_frame_count`: its index parsed, its
    boxes checked to be complete). Raises RenderError naming ``path``.
    """
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    try:
        counted = mp4_frame_count(tmp)
    except (OSError, ValueError, struct.error) as exc:
        raise RenderError(f"cannot write video {path}: the written file does not play back"
                          f" ({first_line(exc)}){free_space_hint(path)}") from None
    if counted != frames:
        raise RenderError(f"cannot write video {path}: {counted} of {frames} frames were"
                          f" written{free_space_hint(path)}")
