"""Shipped, trained fish detectors (.npz weights + .json metadata: docs/detector.md)."""
