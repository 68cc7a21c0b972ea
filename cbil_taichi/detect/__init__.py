"""Fish detection from synthetic clips (the paper's section 8): a CenterNet-style detector in plain torch.

One job a module: ``model`` (the network and its file), ``dataset`` (the `cbil synth` dataset contract: reading,
checking, augmenting), ``targets`` (heatmap and size targets), ``train`` (the resumable training run),
``decode`` (network output -> boxes), ``inputs`` (videos and image files -> clips of K frames), ``evaluate``
(pycocotools metrics with bootstrap intervals), ``isolation`` (the `isolated` rule on tracks), ``real_truth``
(ground-truth boxes of a tracked real video) and ``baseline`` (background segmentation + blob boxes).
"""
