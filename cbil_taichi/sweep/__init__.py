"""`cbil sweep`: grids of trainings and their evaluations on Ray Tune (docs/sweep.md).

spec.py expands a sweep file into a fixed list of trials (no Ray), trial.py runs one trial on the project's
Trainer in its own folder, ray_runner.py hands the trials to Ray Tune (the one module that imports Ray) and
results.py assembles the tables, plots and best priors from the trial folders; command.py is the subcommand.
"""
