"""The per-fish behaviour layer after the controllers (layer.py): a shot's schedule of controllers, blended
over each segment's blend time, then per-fish rules that take over part of a fish's action: flight from a
predator (rules.py) and, in synthetic data sets, abnormal fish. Keyframed inputs (a predator's path) in
keyframes.py. numpy on the School's state; no training code."""
