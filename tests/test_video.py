"""H.264 writer: frames piped to ffmpeg, read back; failures are one RenderError line."""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest

from scn_mujoco.errors import RenderError
from scn_mujoco.video import H264Writer, mp4_frame_count, verify_video

W, H = 64, 48


def frames(n: int) -> list[np.ndarray]:
    """A white square moving right over grey, (H, W, 3) uint8 each."""
    out = []
    for k in range(n):
        f = np.full((H, W, 3), 90, dtype=np.uint8)
        f[10:30, 4 + 3 * k : 24 + 3 * k] = 255
        out.append(f)
    return out


def test_writes_every_frame_and_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "v.mp4"
    with H264Writer(path, (W, H), 25.0) as writer:
        assert writer.pipe_bytes == 0 or writer.pipe_bytes >= 2 * W * H * 3
        for f in frames(12):
            writer.write(f)
    assert writer.frames == 12
    verify_video(path, path, 12)
    reader = iio.get_reader(path)
    try:
        got = [f for f in reader]
        assert reader.get_meta_data()["fps"] == pytest.approx(25.0)
    finally:
        reader.close()
    assert len(got) == 12 and got[0].shape == (H, W, 3)
    for want, have in zip(frames(12), got, strict=True):
        assert np.abs(have.astype(float) - want).mean() < 6  # H.264 at CRF 15
    with pytest.raises(RenderError, match="12 of 7 frames were written"):
        verify_video(path, path, 7)


def test_bad_frames_and_sizes_are_refused(tmp_path: Path) -> None:
    with pytest.raises(RenderError, match="even"):
        H264Writer(tmp_path / "odd.mp4", (W + 1, H), 25.0)
    with pytest.raises(RenderError, match="uint8 of shape"), \
            H264Writer(tmp_path / "x.mp4", (W, H), 25.0) as writer:
        writer.write(np.zeros((H, W, 4), dtype=np.uint8))


def test_ffmpeg_failure_is_one_line_naming_the_path(tmp_path: Path) -> None:
    target = tmp_path / "missing-folder" / "v.mp4"  # ffmpeg cannot create it
    with pytest.raises(RenderError) as info:
        with H264Writer(target, (W, H), 25.0, name="out/v.mp4") as writer:
            for f in frames(40):
                writer.write(f)
    msg = str(info.value)
    assert msg.startswith("cannot write video out/v.mp4: ") and "\n" not in msg
    assert not target.exists()


def test_frame_count_from_the_index_matches_ffmpeg_and_cut_files_fail(tmp_path: Path) -> None:
    import imageio_ffmpeg

    path = tmp_path / "v.mp4"
    with H264Writer(path, (W, H), 25.0) as writer:
        for f in frames(9):
            writer.write(f)
    assert mp4_frame_count(path) == 9 == imageio_ffmpeg.count_frames_and_secs(str(path))[0]
    data = path.read_bytes()
    cut = tmp_path / "cut.mp4"
    for keep in (len(data) - 1, len(data) - 200, len(data) // 2, 9, 0):
        cut.write_bytes(data[:keep])
        with pytest.raises(RenderError, match="does not play back"):
            verify_video(cut, Path("out/v.mp4"), 9)
