"""Experiment files: TOML -> EnvConfig / TrainSpec / conditions, errors, overrides, round trip."""

import math

import pytest

from platoon_env.config import CommsSpec, EnvConfig, Kidnapping, MotionNoise, SlamConfig
from training.experiment import Experiment, ExperimentError, dump, load, loads, parse_seeds
from training.seeds import TEST_SEED_START

FULL = """
name = "faults"

[env]
scenario = "random"
localization = "slam"
n_followers = 3
slam = "improved"
motion = "off"
kidnappings = [{time_s = 60, robot = 2, dx_m = 0.5}]

[env.comms]
loss_probability = 0.3
outages = [[30.0, 5]]

[env.laser]
range_noise_std_m = 0.02

[train]
algorithm = "sac"
timesteps = 20000
seeds = "0-4"
residual = false
safety_shield = false

[train.hparams]
learning_rate = 1e-3
policy_kwargs = {net_arch = [32, 32]}

[evaluation]
episodes = 5
policies = ["paper", "pure_pursuit", "learned"]

[[evaluation.conditions]]
name = "nominal"

[[evaluation.conditions]]
name = "bursty_loss"
seeds = "2000100-2000102"
policies = ["paper", "learned"]

[evaluation.conditions.env.comms]
p_good_to_bad = 0.05

[evaluation.conditions.env.slam.refine]
iterations = 3

[[evaluation.conditions]]
name = "paper_slam"
episodes = 2
[evaluation.conditions.env]
slam = "paper"
"""


@pytest.fixture(scope="module")
def full():
    return loads(FULL, "exp.toml")


def test_env_table_maps_onto_env_config(full):
    env = full.env
    assert env.comms.loss_probability == 0.3  # [env.comms] loss_probability = 0.3 reaches the env
    assert env.comms.outages == ((30.0, 5.0),)
    assert (env.scenario, env.localization, env.n_followers) == ("random", "slam", 3)
    assert env.laser.range_noise_std_m == 0.02
    assert env.slam == SlamConfig.improved()
    assert env.motion == MotionNoise.off()
    assert env.kidnappings == (Kidnapping(time_s=60.0, robot=2, dx_m=0.5),)
    assert isinstance(env.kidnappings[0].time_s, float)  # integers for float fields are stored as floats
    assert env.odometry == EnvConfig().odometry  # what the file does not set keeps its default


def test_env_comms_loss_probability_reaches_the_simulator():
    import platoon_env

    exp = loads("[env]\nmax_cycles = 3\n[env.comms]\nloss_probability = 0.3\n")
    env = platoon_env.parallel_env(config=exp.env)
    assert env.config.comms == CommsSpec(loss_probability=0.3)
    env.close()


def test_train_table(full):
    t = full.train
    assert (t.algorithm, t.timesteps, t.seeds, t.residual, t.safety_shield) == ("sac", 20000, (0, 1, 2, 3, 4),
                                                                               False, False)
    assert t.hparams == {"learning_rate": 1e-3, "policy_kwargs": {"net_arch": [32, 32]}}
    config = t.train_config(3, "runs/sac_3", full.env)
    assert (config.seed, config.algo, config.residual_scale, config.safety_shield) == (3, "sac", None, False)
    assert config.algo_hparams()["learning_rate"] == 1e-3


def test_train_config_carries_the_whole_env(full):
    simple = loads('[env]\nscenario = "random"\nlocalization = "odometry"\nmax_cycles = 50\n'
                   '[env.reward]\ngap_weight_per_m2 = 3.0\n[train]\nseeds = [4]\n')
    config = simple.train_config(4, "runs/x")
    assert config.env == simple.env and config.seed == 4
    config = full.train_config(0, "runs/y")  # faults, kidnappings, SLAM, platoon size: all of [env]
    assert config.env == full.env and config.env.comms.outages == ((30.0, 5.0),)


def test_train_mix_parts_are_overrides_on_env():
    exp = loads('[env]\nscenario = "random"\n[train]\nseeds = [1]\n'
                '[[train.mix]]\nname = "clean"\nworlds = 2\n'
                '[[train.mix]]\nname = "lossy"\nworlds = 3\n[train.mix.env.comms]\nloss_probability = 0.4\n')
    assert [(m.name, m.worlds) for m in exp.train.mix] == [("clean", 2), ("lossy", 3)]
    assert exp.train.mix[0].env == exp.env and exp.train.mix[1].env.comms.loss_probability == 0.4
    config = exp.train_config(1, "runs/m")
    assert config.n_envs == 5 and config.mix == exp.train.mix
    assert loads(dump(exp)) == exp
    with pytest.raises(ExperimentError, match=r"train.n_envs cannot be given with train.mix"):
        loads('[train]\nn_envs = 4\n[[train.mix]]\nname = "a"\nworlds = 2\n')
    with pytest.raises(ExperimentError, match=r"train.mix\[0\].worlds must be an integer in \[1, 1024\], got 0"):
        loads('[[train.mix]]\nname = "a"\nworlds = 0\n')


def test_matrix_expands_every_condition_and_sweeps_keep_their_level():
    exp = loads('[env]\nscenario = "random"\n[evaluation]\nepisodes = 2\n'
                '[evaluation.matrix]\nlocalization = ["ground_truth", "slam"]\nn_followers = [2, 8]\n'
                '[[evaluation.conditions]]\nname = "nominal"\n'
                '[[evaluation.conditions]]\nname = "loss"\nsweep = "loss"\nlevel = 0.5\nmatrix = false\n'
                '[evaluation.conditions.env.comms]\nloss_probability = 0.5\n')
    names = [c.name for c in exp.conditions]
    assert names == ["nominal-gt-n2", "nominal-gt-n8", "nominal-slam-n2", "nominal-slam-n8", "loss"]
    c = exp.condition("nominal-slam-n8")
    assert (c.env.localization, c.env.n_followers) == ("slam", 8)
    assert (exp.condition("loss").sweep, exp.condition("loss").level) == ("loss", 0.5)
    assert loads(dump(exp)) == exp
    with pytest.raises(ExperimentError, match=r"evaluation.conditions\[0\].env.localization is also a key of "
                                              r"evaluation.matrix"):
        loads('[evaluation.matrix]\nlocalization = ["slam"]\n[[evaluation.conditions]]\nname = "a"\n'
              '[evaluation.conditions.env]\nlocalization = "slam"\n')
    with pytest.raises(ExperimentError, match=r"evaluation.matrix: 'bogus' is not a field of EnvConfig"):
        loads('[evaluation.matrix]\nbogus = [1]\n')
    with pytest.raises(ExperimentError, match=r"evaluation.conditions\[0\].sweep and level go together"):
        loads('[[evaluation.conditions]]\nname = "a"\nsweep = "x"\n')


def test_conditions_inherit_and_override(full):
    nominal, bursty, slam = full.conditions
    assert nominal.seeds == tuple(range(TEST_SEED_START, TEST_SEED_START + 5))
    assert nominal.policies == ("paper", "pure_pursuit", "learned")
    assert nominal.env == full.env
    assert bursty.seeds == (2000100, 2000101, 2000102) and bursty.episodes == 3
    assert bursty.policies == ("paper", "learned")
    assert bursty.env.comms.p_good_to_bad == 0.05 and bursty.env.comms.loss_probability == 0.3  # merged on [env]
    assert bursty.env.slam.refine.iterations == 3 and bursty.env.slam.cell_size_m == SlamConfig.improved().cell_size_m
    assert slam.env.slam == SlamConfig.paper() and slam.episodes == 2
    assert full.condition("paper_slam") is slam


def test_defaults_without_tables():
    exp = loads("")
    assert exp.env == EnvConfig()
    assert [c.name for c in exp.conditions] == ["nominal"]
    assert exp.conditions[0].episodes == 10
    assert exp.train.seeds == (0,) and exp.train.safety_shield is True and exp.train.residual is True


def test_preset_table_with_changes():
    exp = loads('[env.slam]\npreset = "improved"\n[env.slam.refine]\niterations = 2\n')
    assert exp.env.slam.refine.iterations == 2 and exp.env.slam.search.rounds == SlamConfig.improved().search.rounds


def test_round_trip(full):
    text = dump(full)
    again = loads(text, "dumped.toml")
    assert again == full
    assert dump(again) == text


def test_load_from_file_with_overrides(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text(FULL)
    exp = load(path, ["train.timesteps=40000", "env.comms.loss_probability=0.5", "env.scenario=paper",
                      "evaluation.conditions.bursty_loss.env.comms.p_good_to_bad=0.1",
                      "evaluation.conditions.1.policies=['zero']", "env.slam.refine.iterations=4",
                      "train.seeds=7-8", "env.kidnappings.0.dx_m=-1"])
    assert exp.train.timesteps == 40000 and exp.train.seeds == (7, 8)
    assert exp.env.comms.loss_probability == 0.5 and exp.env.scenario == "paper"
    assert exp.env.slam.refine.iterations == 4 and exp.env.slam.search.rounds == SlamConfig.improved().search.rounds
    assert exp.env.kidnappings[0].dx_m == -1.0
    bursty = exp.condition("bursty_loss")
    assert bursty.env.comms.p_good_to_bad == 0.1 and bursty.env.comms.loss_probability == 0.5
    assert bursty.policies == ("zero",)


@pytest.mark.parametrize("text, message", [
    ("[env.comms]\nloss_probability = 1.5\n",
     r"^exp.toml: env.comms.loss_probability must be in \[0.0, 1.0\], got 1.5$"),
    ("[env.comms]\nloss_probabilty = 0.1\n", r"^exp.toml: env.comms: unknown field\(s\) \['loss_probabilty'\]"),
    ("[env]\ncomms = 0.3\n", r"^exp.toml: env.comms must be a table, got 0.3$"),
    ("[env]\nslam = 'best'\n", r"^exp.toml: env.slam must be a table or a preset name \(one of \['full', 'improved', "
                               r"'paper'\]\), got 'best'$"),
    ("[env]\nn_followers = 2.5\n", r"^exp.toml: env.n_followers must be an integer >= 1, got 2.5$"),
    ("[env]\nscenario = 3\n", r"^exp.toml: env.scenario must be a scenario name or a Scenario, got 3$"),
    ("[env.laser]\nmount_x_m = 0.3\n", r"^exp.toml: env.laser.mount_x_m must put the sensor on the robot"),
    ("[env.comms]\nrelay = 'yes'\n", r"^exp.toml: env.comms.relay must be a bool, got 'yes'$"),
    ("[env]\nkidnappings = [{robot = 1}]\n", r"^exp.toml: env.kidnappings\[0\].time_s is required$"),
    ("[env]\nkidnappings = [{time_s = 1.0, dtheta_rad = 4.0}]\n",
     r"^exp.toml: env.kidnappings\[0\].dtheta_rad must be in"),
    ("[env]\nkidnappings = {time_s = 1.0}\n", r"^exp.toml: env.kidnappings must be an array of tables"),
    ("[env.slam.refine]\niterations = -1\n", r"^exp.toml: env.slam.refine.iterations must be an integer >= 0, got -1$"),
    ("[train]\ntimesteps = 'lots'\n", r"^exp.toml: train.timesteps must be an integer >= 1 and <= .*, got 'lots'$"),
    ("[train]\nalgorithm = 'dqn'\n", r"^exp.toml: train.algorithm must be one of \('ppo', 'sac'\), got 'dqn'$"),
    ("[train]\nresidual_scale = 5.0\n", r"^exp.toml: train.residual_scale must be in \(0, 2\], got 5.0$"),
    ("[train]\nsafety_shield = 1\n", r"^exp.toml: train.safety_shield must be a bool, got 1$"),
    ("[train]\nseeds = '4-2'\n", r"^exp.toml: train.seeds must be a range \"a-b\" with a <= b"),
    ("[train]\nseeds = [1, 1]\n", r"^exp.toml: train.seeds must hold 1 to 100000 distinct seeds, got \(1, 1\)$"),
    ("[train]\nseed = 3\n", r"^exp.toml: train: unknown field\(s\) \['seed'\] for TrainSpec; its fields are "),
    ("[train.hparams]\nlearning_rate = 2.0\n",
     r"^exp.toml: train.hparams.learning_rate must be a number in \(0, 1\], got 2.0$"),
    ("[evaluation]\nseeds = '0-9'\n", r"^exp.toml: evaluation.seeds must be held-out test seeds \(>= 2000000"),
    ("[evaluation]\nepisodes = 3\nseeds = '2000000-2000009'\n",
     r"^exp.toml: evaluation.episodes must equal the number of seeds \(10\), got 3$"),
    ("[evaluation]\nepisodes = 0\n", r"^exp.toml: evaluation.episodes must be an integer in \[1, 100000\], got 0$"),
    ("[evaluation]\npolicies = ['ppo']\n",
     r"^exp.toml: evaluation.conditions\[0\].policies: 'ppo' is not a policy: give one of paper, pure_pursuit"),
    ("[evaluation]\npolicies = ['no_such_module_x:make']\n",
     r"^exp.toml: evaluation.conditions\[0\].policies: policy 'no_such_module_x:make': cannot import"),
    ("[evaluation]\npolicies = ['runs/missing/model.zip']\n",
     r"^exp.toml: evaluation.conditions\[0\].policies: no model at 'runs/missing/model.zip'$"),
    ("[evaluation]\nconditions = []\n", r"^exp.toml: evaluation.conditions must be a non-empty array of tables"),
    ("[[evaluation.conditions]]\nname = 'a'\n[[evaluation.conditions]]\nname = 'a'\n",
     r"^exp.toml: evaluation.conditions must have distinct names, got \['a', 'a'\]$"),
    ("[[evaluation.conditions]]\nname = 'a b'\n", r"^exp.toml: evaluation.conditions\[0\].name must be a name"),
    ("[[evaluation.conditions]]\nname = 'a'\nrepeats = 2\n",
     r"^exp.toml: evaluation.conditions\[0\]: unknown field\(s\) \['repeats'\] for Condition; its fields are "),
    ("[[evaluation.conditions]]\nname = 'x'\n[evaluation.conditions.env.comms]\nlatency_scans = 1.5\n",
     r"^exp.toml: evaluation.conditions\[0\].env.comms.latency_scans must be an integer in \[0, 1000\], got 1.5$"),
    ("[evaluation]\nrepeat = 1\n", r"^exp.toml: evaluation: unknown key\(s\) \['repeat'\]"),
    ("trian = 1\n", r"^exp.toml: unknown key\(s\) \['trian'\]; the keys are \['name', 'env', 'train', 'evaluation'\]$"),
    ("name = 'a/b'\n", r"^exp.toml: name must be a name of letters"),
    ("[env\n", r"^exp.toml: not valid TOML"),
])
def test_errors_name_file_key_and_value(text, message):
    with pytest.raises(ExperimentError, match=message):
        loads(text, "exp.toml")


@pytest.mark.parametrize("override, message", [
    ("env.comms.loss_probability=1.5", r"^exp.toml: env.comms.loss_probability must be in \[0.0, 1.0\], got 1.5$"),
    ("train.timesteps", r"expected KEY.PATH=VALUE"),
    ("=3", r"expected KEY.PATH=VALUE"),
    ("train.timesteps.x=1", r"train.timesteps is 20000, not a table"),
    ("evaluation.conditions.nope.name=x", r"evaluation.conditions has no element 'nope'"),
    ("evaluation.conditions=[", r"'\[' is not a TOML value"),
    ("train.algorithm=dqn", r"^exp.toml: train.algorithm must be one of \('ppo', 'sac'\), got 'dqn'$"),
])
def test_override_errors(override, message):
    with pytest.raises(ExperimentError, match=message):
        loads(FULL, "exp.toml", [override])


def test_error_is_a_value_error_and_missing_file(tmp_path):
    assert issubclass(ExperimentError, ValueError)
    with pytest.raises(ExperimentError, match=r"missing.toml: cannot read the experiment file"):
        load(tmp_path / "missing.toml")


def test_parse_seeds():
    assert parse_seeds("3-5", "s") == (3, 4, 5)
    assert parse_seeds(7, "s") == (7,)
    assert parse_seeds([9, 2], "s") == (9, 2)
    assert parse_seeds("12", "s") == (12,)
    with pytest.raises(ValueError, match=r"s must hold integers in \[0, 2\^63 - 1\], got -1"):
        parse_seeds([-1], "s")
    with pytest.raises(ValueError, match=r"s must be an integer, a list of integers or a range"):
        parse_seeds("a-b", "s")


def test_experiment_is_frozen(full):
    assert isinstance(full, Experiment)
    with pytest.raises(AttributeError):
        full.name = "x"  # type: ignore[misc]
    assert math.isclose(full.env.laser.fov_rad, math.radians(270.0))
