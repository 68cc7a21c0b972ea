"""`cbil train` and `cbil evaluate` as a user runs them: a tiny run end to end, resume, bad input."""

import csv
import dataclasses
import json

import numpy as np
import pytest

from cbil_taichi.cli import main

TINY = ["--envs", "2", "--fish", "8", "--checkpoint-seconds", "0", "--eval-seconds", "0", "--quiet"]


def rows(path):
    return list(csv.DictReader(open(path)))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "circ"
    assert main(["train", "--task", "circling", "--out", str(out), "--steps", "2048", *TINY, "--eval-seconds", "1"]) == 0
    return out


def test_tiny_run_writes_log_checkpoint_and_prior(tiny_run):
    log = rows(tiny_run / "log.csv")
    assert [int(r["update"]) for r in log] == [1, 2]
    for key in ("task_return", "reward", "reward/bio/walls", "collisions_per_agent_step", "policy_loss"):
        assert np.isfinite(float(log[-1][key])), key
    assert (tiny_run / "checkpoint.npz").is_file() and (tiny_run / "checkpoint.json").is_file()
    meta = json.loads((tiny_run / "prior.json").read_text())
    assert meta["task"] == "circling" and meta["species"] == "tuna" and meta["obs_layout"] == "cbil-obs"
    assert meta["steps"] == 2048 and 0.0 <= meta["final_task_return"] <= 1.0
    assert meta["final_eval_seconds"] == 1.0  # --eval-seconds reaches the final evaluation
    assert "cbil train" in meta["training_command"]
    curve = meta["training_curve"]  # the log's task return against agent-steps travels with the prior
    assert curve["agent_steps"] == [int(r["agent_steps"]) for r in log] and curve["agent_steps"][-1] == 2048
    assert curve["task_return"] == [round(float(r["task_return"]), 4) for r in log]


def test_resume_continues_without_duplicate_rows_from_a_run_started_before_newer_run_fields(tiny_run, tmp_path):
    """--resume picks up at the checkpoint (no update twice), also from a run.json without fields added
    later (they had their defaults then)."""
    import shutil

    run = tmp_path / "old"
    shutil.copytree(tiny_run, run)
    saved = json.loads((run / "run.json").read_text())
    for key in ("bio_weight", "action_std"):
        del saved["run"][key]
    # the layout before the start specification: separate init_prior, init_controller, residual_on fields
    del saved["run"]["start"]
    saved["run"].update(init_prior=None, init_prior_sha256=None, init_controller=None, clone_steps=600,
                        residual_on=None, residual_params={})
    (run / "run.json").write_text(json.dumps(saved))
    assert main(["train", "--task", "circling", "--out", str(run), "--steps", "4096", "--resume", *TINY]) == 0
    assert [int(r["update"]) for r in rows(run / "log.csv")] == [1, 2, 3, 4]
    assert json.loads((run / "prior.json").read_text())["steps"] == 4096


def test_evaluate_runs_the_prior_and_the_rule_controllers(tiny_run, capsys):
    for args in (["--prior", str(tiny_run / "prior.npz")], ["--controller", "rules", "--task", "circling"],
                 ["--controller", "boids", "--task", "alignment"]):
        assert main(["evaluate", *args, "--episodes", "2", "--fish", "8", "--seconds", "1", "--json"]) == 0
        result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert 0.0 <= result["task_return"] <= 1.0 and result["collisions_per_fish_minute"] >= 0


@pytest.mark.parametrize("args,needle", [
    (["--task", "unknown"], "unknown task"),
    (["--task", "circling", "--steps", "-1"], "--steps"),
    (["--task", "circling", "--steps", "x"], "--steps"),
    (["--task", "circling", "--species", "marlin"], "unknown species"),
    (["--task", "circling", "--food", "8"], "apply to --task feeding only"),
    (["--task", "feeding", "--food", "65"], "food_per_env"),
    (["--task", "circling", "--init-prior", "missing.npz"], "not found"),
    (["--task", "circling", "--init-prior", "x.npz", "--init-controller", "boids"], "pass one of them"),
    (["--task", "cohesion", "--init-controller", "boids", "--teacher-params", "{\"cohesoin\": 2}"], "unknown"),
    (["--task", "cohesion", "--init-controller", "boids", "--teacher-params", "[1]"], "JSON object"),
    (["--task", "cohesion", "--teacher-params", "{}"], "needs --init-controller"),
    (["--task", "cohesion", "--teacher-coef", "1.0"], "needs a teacher"),
    (["--task", "cohesion", "--teacher", "rules"], "pass --teacher-coef too"),
    (["--task", "cohesion", "--init-controller", "rules", "--teacher-loss", "executed"], "pass --teacher-coef too"),
    (["--task", "cohesion", "--init-controller", "boids", "--teacher", "rules", "--teacher-coef", "1"],
     "drop --teacher"),
    (["--task", "cohesion", "--init-controller", "rules", "--teacher-coef", "-1"], "--teacher-coef"),
    (["--task", "circling", "--bio-weight", "-0.1"], "--bio-weight"),
    (["--task", "circling", "--bio-weight", "nan"], "--bio-weight"),
    (["--task", "circling", "--action-std", "0"], "--action-std"),
    (["--task", "circling", "--episode-seconds", "0"], "--episode-seconds"),
    (["--task", "circling", "--residual-params", "{}"], "needs --residual-on"),
    (["--task", "circling", "--residual-on", "rules", "--init-controller", "rules"], "pass one of them"),
    (["--task", "circling", "--residual-on", "rules", "--residual-params", "{\"wall_brak\": 5}"], "unknown"),
    (["--task", "circling", "--residual-on", "rules", "--residual-params", "{5}"], "not valid JSON"),
    (["--task", "circling", "--residual-on", "kalman"], "--residual-on"),
    (["--task", "circling", "--episode-seconds", "-6"], "--episode-seconds"),
    (["--task", "none", "--style-input", "latents+motion"], "applies to --method cbil|amp"),
])
def test_train_bad_input(tmp_path, capsys, args, needle):
    assert main(["train", "--out", str(tmp_path / "r"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "r").exists()


def test_resume_on_an_incompatible_run_is_refused_and_changes_nothing(tiny_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "circ"
    shutil.copytree(tiny_run, run)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert main(["train", "--task", "alignment", "--out", str(run), "--steps", "4096", "--resume", *TINY]) == 2
    assert "differs" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    assert main(["train", "--task", "circling", "--out", str(tmp_path / "none"), "--resume", *TINY]) == 2


def test_a_new_run_never_overwrites_an_old_one(tiny_run, capsys):
    assert main(["train", "--task", "circling", "--out", str(tiny_run), "--steps", "2048", *TINY]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_evaluate_rejects_bad_priors(tiny_run, tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    (tmp_path / "bad.json").write_text((tiny_run / "prior.json").read_text())
    assert main(["evaluate", "--prior", str(bad)]) == 2
    assert main(["evaluate", "--prior", str(tmp_path / "missing.npz")]) == 2
    assert main(["evaluate", "--prior", str(tiny_run / "prior.npz"), "--task", "feeding"]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 3 and all(e.startswith("error: ") for e in errors)


# SIGKILL and --resume: tests/test_train_imitation.py kills a `cbil train --method cbil` run (the same
# Trainer, checkpoint and log code, with the discriminator's state as well) and checks every update once.


def test_fine_tuning_starts_from_the_prior_and_checks_its_task(tiny_run, tmp_path, capsys):
    """--init-prior copies the prior's policy, so the run starts where the prior stands."""
    from cbil_taichi.config import load_species
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.learn.trainer import RunConfig, Start, Trainer

    prior = load_prior(tiny_run / "prior.npz")
    run = RunConfig(task="circling", species="tuna", envs=2, fish=8,
                    start=Start("prior", prior=str(tiny_run / "prior.npz"), prior_sha256=prior.metadata["npz_sha256"]))
    trainer = Trainer(run, tmp_path / "ft", load_species("tuna"))
    trainer.start(resume=False)
    obs = np.random.default_rng(0).normal(size=(32, prior.obs_dim)).astype(np.float32)
    import torch

    ours = trainer.ppo.act_deterministic(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(ours, prior.act(obs), atol=1e-5)

    assert main(["train", "--task", "alignment", "--out", str(tmp_path / "x"), "--steps", "2048",
                 "--init-prior", str(tiny_run / "prior.npz"), *TINY]) == 2
    assert "trained for 'circling'" in capsys.readouterr().err
    out = tmp_path / "ft2"
    assert main(["train", "--task", "circling", "--out", str(out), "--steps", "2048",
                 "--init-prior", str(tiny_run / "prior.npz"), *TINY]) == 0
    meta = json.loads((out / "prior.json").read_text())
    assert meta["fine_tuned_from"]["npz_sha256"] == prior.metadata["npz_sha256"]
    log = rows(out / "log.csv")
    assert float(log[0]["approx_kl"]) == 0.0  # the first updates train the critic alone


def test_action_std_bio_weight_and_episode_seconds_reach_the_run_and_the_prior(tiny_run, tmp_path):
    """--action-std: the actor's mean stays the prior's, only its std changes (and is recorded)."""
    import torch

    from cbil_taichi.config import load_species
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.learn.trainer import RunConfig, Start, Trainer

    prior = load_prior(tiny_run / "prior.npz")
    run = RunConfig(task="circling", species="tuna", envs=2, fish=8, action_std=0.2,
                    start=Start("prior", prior=str(tiny_run / "prior.npz"), prior_sha256=prior.metadata["npz_sha256"]))
    trainer = Trainer(run, tmp_path / "ft", load_species("tuna"))
    trainer.start(resume=False)
    np.testing.assert_allclose(trainer.ppo.model.log_std.detach().exp().numpy(), 0.2, rtol=1e-6)
    assert not np.allclose(prior.log_std, np.log(0.2))
    obs = np.random.default_rng(0).normal(size=(16, prior.obs_dim)).astype(np.float32)
    np.testing.assert_allclose(trainer.ppo.act_deterministic(torch.from_numpy(obs)).numpy(), prior.act(obs),
                               atol=1e-5)

    out = tmp_path / "ft_cli"
    assert main(["train", "--task", "circling", "--out", str(out), "--steps", "2048", "--init-prior",
                 str(tiny_run / "prior.npz"), "--action-std", "0.3", "--bio-weight", "0.05", *TINY]) == 0
    meta = json.loads((out / "prior.json").read_text())
    assert meta["initial_action_std"] == 0.3 and meta["bio_weight"] == 0.05
    saved = json.loads((out / "run.json").read_text())["run"]
    assert saved["action_std"] == 0.3 and saved["bio_weight"] == 0.05


def test_feeding_trains_with_more_food_and_evaluates_with_the_default(tmp_path):
    out = tmp_path / "feed"
    assert main(["train", "--task", "feeding", "--food", "32", "--feed-reach", "1.5", "--out", str(out),
                 "--steps", "1024", *TINY]) == 0
    meta = json.loads((out / "prior.json").read_text())
    assert meta["training_task_overrides"] == {"food_per_env": 32, "feed_reach_bl": 1.5}
    assert meta["final_task_return"] is None and meta["final_eval_seconds"] == 0  # --eval-seconds 0 skips it
    saved = json.loads((out / "run.json").read_text())
    assert saved["run"]["train_task"] == {"food_per_env": 32, "feed_reach_bl": 1.5}


def test_cloning_a_rule_controller_fits_its_actions():
    """--init-controller: the cloned actor is far closer to the teacher than the untrained one."""
    from cbil_taichi.config import CageConfig, TaskConfig, load_species
    from cbil_taichi.learn.clone import CLONE_LOG_STD, clone_controller
    from cbil_taichi.learn.ppo import PPO, PPOConfig
    from cbil_taichi.env.vec_env import SchoolEnv

    env = SchoolEnv(load_species("tuna"), CageConfig(), TaskConfig(name="cohesion"), num_envs=2,
                    agents_per_env=20)
    ppo = PPO.for_env(env, PPOConfig(hidden=(64, 64)))
    report = clone_controller(env, ppo, "boids", steps=100, seed=0)
    assert report["clone_samples"] == 100 * 40
    assert report["clone_mse_held_out"] < 0.6 * report["clone_mse_before"]
    assert ppo.model.log_std.detach()[0].item() == CLONE_LOG_STD


def test_teacher_coef_keeps_imitating_the_cloned_teacher(tmp_path):
    """--teacher-coef: the teacher labels every rollout; the loss is logged and the prior records it."""
    out = tmp_path / "ks"
    assert main(["train", "--task", "alignment", "--out", str(out), "--steps", "5120", "--init-controller", "rules",
                 "--clone-steps", "20", "--teacher-params", "{\"wall_turn\": 1.0}", "--teacher-coef", "2.0",
                 *TINY]) == 0
    log = rows(out / "log.csv")
    losses = [float(r["teacher_loss"]) for r in log]
    assert all(np.isfinite(losses)) and max(losses) > 0
    meta = json.loads((out / "prior.json").read_text())
    assert meta["imitated_teacher"] == {"controller": "rules", "teacher_params": {"wall_turn": 1.0},
                                        "teacher_coef": 2.0, "teacher_loss": "mse"}
    assert meta["cloned_from"]["teacher_params"] == {"wall_turn": 1.0}


def test_teacher_coef_while_fine_tuning_a_prior(tiny_run, tmp_path):
    out = tmp_path / "ft_teacher"
    assert main(["train", "--task", "circling", "--out", str(out), "--steps", "5120", "--init-prior",
                 str(tiny_run / "prior.npz"), "--teacher", "rules", "--teacher-coef", "1.0", "--teacher-loss",
                 "executed", *TINY]) == 0
    meta = json.loads((out / "prior.json").read_text())
    assert meta["imitated_teacher"]["controller"] == "rules" and "fine_tuned_from" in meta
    assert meta["imitated_teacher"]["teacher_loss"] == "executed"
    assert max(float(r["teacher_loss"]) for r in rows(out / "log.csv")) > 0


def test_a_residual_prior_starts_as_its_base_rule_and_runs_it_in_the_controller(tmp_path, capsys):
    """Before PPO touches the actor (1,024 steps are critic warm-up only) a residual prior acts
    exactly as its base rule; the learned controller and `cbil evaluate` run that rule under it;
    fine-tuning it keeps its base, and a different base is refused."""
    from cbil_taichi.config import CageConfig, SimConfig, TaskConfig, load_species
    from cbil_taichi.controllers.learned import LearnedController
    from cbil_taichi.controllers.task_rules import GoalRuleController, GoalRuleParams
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.sim.school import School

    out = tmp_path / "res"
    params = {"wall_brake": 5.0, "wall_turn": 1.5}
    assert main(["train", "--task", "circling", "--out", str(out), "--steps", "1024", "--residual-on", "rules",
                 "--residual-params", json.dumps(params), *TINY]) == 0
    meta = json.loads((out / "prior.json").read_text())
    assert meta["residual_on"] == {"controller": "rules", "params": params}
    start = json.loads((out / "run.json").read_text())["run"]["start"]
    assert start["kind"] == "residual" and start["controller"] == "rules" and start["params"] == params

    species = load_species("tuna")
    school = School(species, CageConfig(), SimConfig(num_agents=40, seed=3))
    learned = LearnedController(load_prior(out / "prior.npz"), TaskConfig(name="circling"), seed=5)
    learned.bind(school)
    rule = GoalRuleController(learned.tasks, GoalRuleParams(**params))
    rule.bind(school)
    for _ in range(3):
        actions = learned.act(school).copy()
        np.testing.assert_allclose(actions, rule.act(school), atol=1e-6)
        school.step(actions)

    assert main(["evaluate", "--prior", str(out / "prior.npz"), "--episodes", "2", "--fish", "8", "--seconds", "1",
                 "--json"]) == 0
    assert 0.0 <= json.loads(capsys.readouterr().out.strip().splitlines()[-1])["task_return"] <= 1.0

    assert main(["train", "--task", "circling", "--out", str(tmp_path / "ft"), "--steps", "1024", "--init-prior",
                 str(out / "prior.npz"), *TINY]) == 0
    assert json.loads((tmp_path / "ft" / "prior.json").read_text())["residual_on"] == meta["residual_on"]
    capsys.readouterr()
    assert main(["train", "--task", "circling", "--out", str(tmp_path / "ft2"), "--steps", "1024", "--init-prior",
                 str(out / "prior.npz"), "--residual-on", "rules", *TINY]) == 2
    assert "drop --residual-on" in capsys.readouterr().err
    assert not (tmp_path / "ft2").exists()


def test_the_python_api_trains_the_same_prior_as_cbil_train(tiny_run, tmp_path):
    """Trainer driven from Python with the configuration of the tiny `cbil train` run writes the same prior:
    the same .npz bytes and the same .json but for the wall-clock fields."""
    from cbil_taichi.config import default_cage, load_species
    from cbil_taichi.learn.trainer import RunConfig, Trainer

    cli_meta = json.loads((tiny_run / "prior.json").read_text())
    species = load_species("tuna")
    run = RunConfig(task="circling", species="tuna", envs=2, fish=8)
    cli_run = json.loads((tiny_run / "run.json").read_text())["run"]
    assert json.loads(json.dumps(dataclasses.asdict(run))) == cli_run  # the CLI's configuration is this one
    trainer = Trainer(run, tmp_path / "api", species, default_cage(species), checkpoint_seconds=0,
                      command=cli_meta["training_command"])
    trainer.start(resume=False)
    trainer.train(2048, progress=False)
    path = trainer.export_prior(tmp_path / "api" / "prior.npz", trainer.evaluate(1.0), 1.0)
    assert path.read_bytes() == (tiny_run / "prior.npz").read_bytes()
    api_meta = json.loads(path.with_suffix(".json").read_text())
    clock = ("training_seconds", "created")
    assert {k: v for k, v in api_meta.items() if k not in clock} == {k: v for k, v in cli_meta.items() if k not in clock}


def test_a_start_names_what_it_needs():
    from cbil_taichi.learn.trainer import Start

    assert Start().residual_base() is None
    assert Start("residual", controller="rules", params={"goal": 2}).residual_base() == ("rules", {"goal": 2})
    assert Start("prior", prior="p.npz").residual_base() is None  # a plain prior fine-tuned
    for bad in (dict(kind="warm"), dict(kind="prior"), dict(kind="clone"), dict(kind="scratch", controller="boids"),
                dict(kind="residual", prior="p.npz", controller="rules")):
        with pytest.raises(ValueError):
            Start(**bad)
