"""Frame sinks: MP4 (H.264 through imageio-ffmpeg's ffmpeg), GIF (Pillow), PNG sequences.

Every sink has one contract: ``write(index, image)`` for each frame in order (``index``
is the frame's number in the render, which names a PNG; a video takes its frames in the
order given), then ``close()`` when all are written, or ``abort()`` on a failure.

Every file is written under a temporary name in its own folder and renamed when whole;
an error or interrupt removes the temporary file. MP4 frames stream into ffmpeg as they
are drawn, so memory stays flat however long the animation. PNGs never touch ffmpeg.
"""
from __future__ import annotations

import contextlib
import glob
import os
import re

import numpy as np

from .atomic import atomic_path
from .errors import EncoderError, FoamError, SceneError

FORMATS = ("mp4", "gif", "png")
_HASHES = re.compile(r"#+")


def format_of(output: str, override: str | None = None) -> str:
    """The output format from the file name (or ``--format``)."""
    if override:
        return override
    ext = os.path.splitext(output)[1].lower().lstrip(".")
    if ext in FORMATS:
        return ext
    raise SceneError("cannot tell the format from the name: use .mp4, .gif, or a .png "
                     "pattern like frames/f_####.png (or --format)", output)


def frame_path(pattern: str, frame: int) -> str:
    """``frames/f_####.png`` -> ``frames/f_0042.png`` (Blender's # padding)."""
    runs = _HASHES.findall(os.path.basename(pattern))
    if not runs:
        stem, ext = os.path.splitext(pattern)
        return f"{stem}_{frame:04d}{ext}"
    run = runs[-1]
    head, _, tail = pattern.rpartition(run)
    return f"{head}{frame:0{len(run)}d}{tail}"


def check_size(fmt: str, width: int, height: int, key_error) -> None:
    """Refuse sizes the codec cannot take (never resize silently)."""
    if fmt == "mp4" and (width % 2 or height % 2):
        raise key_error("render.width" if width % 2 else "render.height",
                        f"H.264 (yuv420p) needs an even width and height (got {width}x{height})")


def ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg
        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:       # missing package or binary
        raise EncoderError(f"foamsim: ffmpeg not found ({exc}); pip install imageio-ffmpeg, "
                           "or set IMAGEIO_FFMPEG_EXE to an ffmpeg binary") from None
    if not os.path.exists(exe):
        raise EncoderError(f"foamsim: ffmpeg not found at {exe}; set IMAGEIO_FFMPEG_EXE")
    return exe


def count_video_frames(path: str) -> int:
    """Frames in a video file by demuxing it (no decoding); 0 if ffmpeg cannot read it."""
    import subprocess
    try:
        res = subprocess.run([ffmpeg_exe(), "-nostdin", "-i", path, "-map", "0:v:0", "-c", "copy",
                              "-f", "null", "-"], capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired):
        return 0
    counts = re.findall(r"frame=\s*(\d+)", res.stderr)
    return int(counts[-1]) if res.returncode == 0 and counts else 0


class Mp4Writer:
    """H.264, yuv420p, CRF quality; frames are streamed into ffmpeg."""

    def __init__(self, path: str, width: int, height: int, fps: float, crf: int = 20):
        self.path, self.size = path, (width, height)
        self._ctx = atomic_path(path)
        self.tmp = self._ctx.__enter__()
        import imageio_ffmpeg
        ffmpeg_exe()
        self._gen = imageio_ffmpeg.write_frames(
            self.tmp, self.size, fps=fps, codec="libx264", pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p", quality=None, macro_block_size=1, ffmpeg_log_level="error",
            output_params=["-crf", str(crf), "-movflags", "+faststart", "-f", "mp4"])
        try:
            self._gen.send(None)
        except Exception as exc:
            self.abort()
            raise EncoderError(f"foamsim: ffmpeg could not start: {exc}") from None
        self.frames = 0

    def write(self, index: int, image: np.ndarray) -> None:
        try:
            self._gen.send(np.ascontiguousarray(image))
        except Exception as exc:
            self.abort()
            raise EncoderError(f"foamsim: {self.path}: ffmpeg failed: {exc}") from None
        self.frames += 1

    def close(self) -> None:
        try:
            self._gen.close()
        except Exception as exc:
            self.abort()
            raise EncoderError(f"foamsim: {self.path}: ffmpeg failed: {exc}") from None
        if self.frames == 0:
            self.abort()
            raise FoamError(f"foamsim: {self.path}: no frames to write")
        # ffmpeg's exit status does not come back through the pipe: read the file back, so a
        # truncated video (full disk, killed encoder) is never renamed into place
        found = count_video_frames(self.tmp)
        if found != self.frames:
            self.abort()
            raise EncoderError(f"foamsim: cannot write {self.path}: ffmpeg wrote {found} of "
                               f"{self.frames} frames (disk full?); nothing was left under that name")
        self._ctx.__exit__(None, None, None)

    def abort(self) -> None:
        with contextlib.suppress(Exception):
            self._gen.close()
        with contextlib.suppress(Exception):
            self._ctx.__exit__(FoamError, FoamError("aborted"), None)


class GifWriter:
    """Animated GIF through Pillow: each frame is palettised as it arrives (1 byte a pixel)."""

    def __init__(self, path: str, width: int, height: int, fps: float, crf: int = 0):
        self.path = path
        self.duration = max(20, int(round(1000.0 / fps / 10.0)) * 10)   # GIF counts in 10 ms
        self._frames = []
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise FoamError(f"foamsim: cannot write {path}: folder {folder} does not exist")

    def write(self, index: int, image: np.ndarray) -> None:
        from PIL import Image
        self._frames.append(Image.fromarray(image).quantize(colors=255, method=Image.Quantize.MEDIANCUT,
                                                             dither=Image.Dither.FLOYDSTEINBERG))

    def close(self) -> None:
        if not self._frames:
            raise FoamError(f"foamsim: {self.path}: no frames to write")
        with atomic_path(self.path) as tmp:
            first, rest = self._frames[0], self._frames[1:]
            with open(tmp, "wb") as fh:
                first.save(fh, format="GIF", save_all=True, append_images=rest,
                           duration=self.duration, loop=0, disposal=1, optimize=False)
                fh.flush()
                os.fsync(fh.fileno())

    def abort(self) -> None:
        self._frames = []


class PngSequenceWriter:
    """One PNG per frame, named by the # pattern; each written whole, then renamed."""

    def __init__(self, pattern: str, width: int, height: int, fps: float = 0, crf: int = 0):
        self.pattern = pattern
        folder = os.path.dirname(os.path.abspath(pattern))
        os.makedirs(folder, exist_ok=True)

    def write(self, index: int, image: np.ndarray) -> None:
        data = png_bytes(image)
        with atomic_path(frame_path(self.pattern, index)) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())

    def close(self) -> None:
        pass             # every frame was renamed into place when it was whole

    def abort(self) -> None:
        pass             # the frames written are whole; the one being written was removed


class ContactSheet:
    """A PNG grid of some of the frames, each labelled with its number and time: a quick
    look at a render without playing it. It keeps a thumbnail of each frame in ``picks``
    and writes the sheet whole when the render closes."""

    THUMB_WIDTH = 320            # pixels across a thumbnail
    COLUMNS = 4

    def __init__(self, path: str, picks: list[int], fps: float, width: int, height: int):
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise FoamError(f"foamsim: cannot write {path}: folder {folder} does not exist")
        self.path, self.picks, self.fps = path, set(picks), fps
        scale = min(1.0, self.THUMB_WIDTH / width)
        self.thumb = (max(1, round(width * scale)), max(1, round(height * scale)))
        self._thumbs: dict = {}

    @staticmethod
    def pick(frames: list[int], count: int) -> list[int]:
        """``count`` frames spread evenly over ``frames``, the first and the last among them."""
        if len(frames) <= count:
            return list(frames)
        at = np.unique(np.round(np.linspace(0, len(frames) - 1, count)).astype(int))
        return [frames[k] for k in at]

    def write(self, index: int, image: np.ndarray) -> None:
        if index in self.picks:
            from PIL import Image
            self._thumbs[index] = Image.fromarray(image).resize(self.thumb, Image.Resampling.LANCZOS)

    def close(self) -> None:
        from PIL import Image, ImageDraw, ImageFont
        if not self._thumbs:
            return
        label_h, gap = 22, 4
        cols = min(self.COLUMNS, len(self._thumbs))
        rows = -(-len(self._thumbs) // cols)
        w, h = self.thumb
        sheet = Image.new("RGB", (cols * (w + gap) + gap, rows * (h + label_h + gap) + gap), (24, 24, 28))
        draw = ImageDraw.Draw(sheet)
        font = ImageFont.load_default(size=14)
        for k, index in enumerate(sorted(self._thumbs)):
            x, y = gap + (k % cols) * (w + gap), gap + (k // cols) * (h + label_h + gap)
            sheet.paste(self._thumbs[index], (x, y))
            draw.text((x + 2, y + h + 3), f"frame {index}   t = {index / self.fps:.3f} s",
                      fill=(230, 230, 230), font=font)
        with atomic_path(self.path) as tmp:
            sheet.save(tmp, format="PNG")

    def abort(self) -> None:
        self._thumbs = {}


class Sinks:
    """Several sinks fed the same frames (a video and its contact sheet), as one sink."""

    def __init__(self, *sinks):
        self.sinks = sinks

    def write(self, index: int, image: np.ndarray) -> None:
        for sink in self.sinks:
            sink.write(index, image)

    def close(self) -> None:
        for k, sink in enumerate(self.sinks):
            try:
                sink.close()
            except BaseException:
                for later in self.sinks[k + 1:]:
                    later.abort()
                raise

    def abort(self) -> None:
        for sink in self.sinks:
            with contextlib.suppress(Exception):
                sink.abort()


def png_bytes(image: np.ndarray) -> bytes:
    """One frame as a PNG file's bytes: the encoding every PNG foamsim writes uses (a farm's
    workers send frames this way, so their files equal a single render's byte for byte)."""
    import io

    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def png_image(data: bytes) -> np.ndarray:
    """The (h, w, 3) uint8 pixels of PNG bytes (png_bytes's inverse)."""
    import io

    from PIL import Image
    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"))


def open_writer(fmt: str, path: str, width: int, height: int, fps: float, crf: int):
    cls = {"mp4": Mp4Writer, "gif": GifWriter, "png": PngSequenceWriter}[fmt]
    return cls(path, width, height, fps, crf)


def encode_sequence(pattern: str, output: str, fps: float = 30.0, crf: int = 20) -> int:
    """Join the PNG frames matching ``pattern`` (in frame order) into ``output``; returns frames."""
    from PIL import Image
    glob_pattern = _HASHES.sub(lambda m: "[0-9]" * len(m.group(0)), pattern)
    files = sorted(f for f in glob.glob(glob_pattern) if ".part-" not in f)
    if not files:
        raise SceneError(f"no frames match {pattern}", pattern)
    with Image.open(files[0]) as im:
        width, height = im.size
    fmt = format_of(output)
    if fmt == "png":
        raise SceneError("encode writes .mp4 or .gif", output)
    check_size(fmt, width, height, lambda key, msg: SceneError(msg, files[0]))
    writer = open_writer(fmt, output, width, height, fps, crf)
    try:
        for k, f in enumerate(files):
            with Image.open(f) as im:
                if im.size != (width, height):
                    raise SceneError(f"frame is {im.size[0]}x{im.size[1]}, the first was "
                                     f"{width}x{height}", f)
                writer.write(k, np.asarray(im.convert("RGB")))
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return len(files)
