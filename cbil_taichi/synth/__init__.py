"""`cbil synth`: annotated synthetic datasets of fish schools in which some fish behave abnormally (the paper's
section 8), for training detectors. One module per job:

* ``spec.py``: what a run makes (``SynthSpec``, validated; ``parse_abnormal``; the fixed categories);
* ``world.py``: the simulated world and its camera (a reference scene or a species in its cage);
* ``clips.py``: schools simulated with abnormal fish from the behaviour layer, cut into clips of K frames;
* ``render.py``: every fish drawn at image resolution from the silhouette renderer's body, with the masks,
  boxes and occlusion of the same drawing;
* ``look.py``: the background (tank floor, walls, lighting) and fish tone, randomised around the recording's;
* ``augment.py``: noise, blur, contrast, compression;
* ``labels.py``: COCO and YOLO labels, written and read back;
* ``card.py``: the dataset card and the contact sheet;
* ``dataset.py``: the whole dataset, written into a temporary folder and renamed onto ``--out`` at the end.

The format is docs/synth.md's (the dataset contract).
"""
