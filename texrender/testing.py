"""Test helpers: :func:`assert_images_close` compares images and explains a failure.

On failure it writes the actual, expected and difference images beside each other (as Mitsuba's
render tests do with ``error_output/``), so a failing CI log points at files to look at.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from texrender.golden import Comparison, Status, compare_images, write_difference_image, \
    write_image

DEFAULT_DIFF_DIR = "test-output"


def assert_images_close(actual, expected, *, fail: float = 1e-6, failpercent: float = 0.0,
                        hardfail: float = math.inf, channels=None, diff_dir=None,
                        name: str | None = None) -> Comparison:
    """Assert that ``actual`` matches ``expected`` (paths, arrays or {channel: array} dicts).

    The verdict is :func:`texrender.golden.compare_images` with the warning thresholds equal to
    the failure ones: a layer fails when more than ``failpercent`` % of its pixels have a channel
    off by more than ``fail``, when one value is off by more than ``hardfail``, or when it holds
    NaN/Inf. Sizes or channel sets that differ, or an unreadable file, fail too.

    On failure, raises AssertionError naming the layer, the worst pixel (x, y), its channel and
    both values, the metrics, and the images written to ``diff_dir`` (default ``test-output/``
    in the current directory): ``NAME-actual.exr``, ``NAME-expected.exr``, ``NAME-diff.exr``
    (``|actual - expected|`` per channel) and ``NAME-heatmap.png``. ``NAME`` defaults to the
    running pytest test, else the actual file's stem, else ``image``.
    Returns the comparison when it passes.
    """
    comparison = compare_images(expected, actual, channels=channels, fail=fail,
                                failpercent=failpercent, hardfail=hardfail, warn=fail,
                                warnpercent=failpercent, hardwarn=hardfail)
    if comparison.passed:
        return comparison
    written = _write_artifacts(comparison, Path(diff_dir or DEFAULT_DIFF_DIR),
                               _artifact_name(name, actual))
    raise AssertionError(_failure_message(comparison, written, actual, expected))


def _artifact_name(name: str | None, actual) -> str:
    if name is None:
        current = os.environ.get("PYTEST_CURRENT_TEST", "")
        if current:
            name = current.split("::")[-1].rsplit(" ", 1)[0]
        elif isinstance(actual, (str, os.PathLike)):
            name = Path(actual).stem
        else:
            name = "image"
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "image"


def _write_artifacts(comparison: Comparison, directory: Path, name: str) -> dict[str, Path]:
    written = {}
    if comparison.test_channels is not None:
        written["actual"] = write_image(directory / f"{name}-actual.exr",
                                        comparison.test_channels)
    if comparison.reference_channels is not None:
        written["expected"] = write_image(directory / f"{name}-expected.exr",
                                          comparison.reference_channels)
    if comparison.size is not None:
        written["difference"] = write_difference_image(comparison, directory / f"{name}-diff.exr")
        written["heatmap"] = write_difference_image(comparison, directory / f"{name}-heatmap.png",
                                                    heatmap=True)
    return written


def _failure_message(comparison: Comparison, written: dict[str, Path], actual, expected) -> str:
    th = comparison.thresholds
    sources = [f"{role} {image}" for role, image in (("actual", actual), ("expected", expected))
               if isinstance(image, (str, os.PathLike))]
    lines = [f"images differ ({comparison.status.label})" + (": " + ", ".join(sources)
                                                             if sources else "")]
    if comparison.message:
        lines.append(f"  {comparison.message}")
    failing = sorted((l for l in comparison.layers if l.status >= Status.WARNING),
                     key=lambda l: (l.status, l.nonfinite_count > 0, l.max_error), reverse=True)
    for layer in failing:
        lines.append(f"  layer '{layer.name}' ({', '.join(layer.channels)}):")
        if layer.max_pixel is not None:
            ref_value, test_value = layer.max_values
            lines.append(f"    worst pixel ({layer.max_pixel[0]}, {layer.max_pixel[1]}) channel "
                         f"{layer.max_channel}: actual {test_value:.9g}, expected "
                         f"{ref_value:.9g} (|diff| {layer.max_error:.6g})")
        if layer.first_nonfinite is not None:
            f = layer.first_nonfinite
            image = {"reference": "expected", "test": "actual"}.get(f.image, f.image)
            lines.append(f"    {layer.nonfinite_count} pixel(s) with NaN/Inf, first at "
                         f"({f.x}, {f.y}) channel {f.channel} in {image}")
        psnr = "inf" if math.isinf(layer.psnr) else f"{layer.psnr:.4g} dB"
        lines.append(f"    mean {layer.mean_error:.6g}, RMSE {layer.rms_error:.6g}, PSNR {psnr}, "
                     f"max {layer.max_error:.6g}; {layer.fail_count} of {layer.pixels} pixels "
                     f"({layer.fail_percent:.3g}%) over fail={th.fail:g} "
                     f"(failpercent={th.failpercent:g}, hardfail={th.hardfail:g})")
    for kind, path in written.items():
        lines.append(f"  {kind + ':':<12}{path}")
    return "\n".join(lines)


def write_float_exr(path, pixels) -> str:
    """Write ``pixels`` ((H, W) or (H, W, C), any numbers) as a float32 EXR, as stored: for
    tests that need an exact input image (textures, environment maps). Returns the path."""
    import numpy as np

    from texrender.output.writers import write_image

    return str(write_image(path, np.asarray(pixels, dtype=np.float32), format="float"))
