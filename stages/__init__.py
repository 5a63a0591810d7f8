"""The pipeline's stages: each module does one step of the work over a run folder."""
import os

# FFmpeg inside OpenCV prints its own log lines (e.g. "moov atom not found") on stderr; a bad
# video is reported once, by us, as an InputError. Must be set before cv2 opens a capture.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
# Rendering (compare, the sample generator) is offscreen: MuJoCo's EGL backend works without a
# display (Mesa's EGL). Must be set before mujoco is first imported; a user's own choice wins.
os.environ.setdefault("MUJOCO_GL", "egl")
