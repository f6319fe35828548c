"""Outputs: the AOV registry and the atomic EXR/PNG writers."""

from texrender.output.aovs import AOVS, AOVSpec, aov_spec
from texrender.output.writers import (aov_png_path, atomic_paths, check_writable, write_aov_png,
                                      write_exr, write_image, write_light_depth, write_outputs, write_png,
                                      write_text)

__all__ = ["AOVS", "AOVSpec", "aov_png_path", "aov_spec", "atomic_paths", "check_writable",
           "write_aov_png", "write_exr", "write_image", "write_light_depth", "write_outputs", "write_png",
           "write_text"]
