"""Training and evaluation of learned platooning policies (extras ``train`` and ``rllib``).

Modules (each imports torch / stable-baselines3 / ray only when used):

=====================  ======================================================================
module                 what it holds
=====================  ======================================================================
``vec_env``            :class:`~training.vec_env.PlatoonVecEnv`: PettingZoo parallel env ->
                       SB3 ``VecEnv``, one slot per follower (one shared policy), residual mode,
                       seeded episodes, optional worker subprocess; :func:`~training.vec_env.make_vec_env`
``train``              :func:`~training.train.train` (``platoon train``)
``evaluate``           :func:`~training.evaluate.evaluate` (``platoon evaluate``): every policy on
                       the same held-out episodes -> ``results.md``, ``results.json``, ``errors.png``
``policy``             :func:`~training.policy.load_model`, :class:`~training.policy.LearnedPolicy`
                       (a saved model as a ``platoon_env.analysis.episodes.Policy``)
``config``             :class:`~training.config.TrainConfig`, default hyper-parameters, EnvConfig <-> JSON
``seeds``              the disjoint training / validation / test seed ranges
``callbacks``          tqdm progress bar, VecNormalize saving with the best model, throughput
``rllib_train``        PPO on Ray RLlib through ``ParallelPettingZooEnv`` (``platoon rllib``)
``cli``                registers ``platoon train`` and ``platoon evaluate``
=====================  ======================================================================

The Gymnasium single-agent view is :class:`platoon_env.envs.single.PlatoonFollowerEnv`
(``gymnasium.make("platoon_env/PlatoonFollower-v2")`` after ``import platoon_env.envs``).
The shipped policies live in ``training/policies/`` (package data; :func:`training.policy.shipped_policy`,
see ``training/RESULTS.md``).
"""

__all__: list[str] = []
