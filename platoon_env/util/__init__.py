"""The bottom layer: geometry on SE(2), the serial/parallel kernel builds, per-world packed arrays,
the shared thread pool and files written whole. Imports nothing else of the package."""
