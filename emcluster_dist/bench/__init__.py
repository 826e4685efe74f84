"""`emcluster bench ...`: measurements that print their figures (docs/results.md).

learner: TD3 env steps/s (updates included) of (a) a learner actor with its
       replay actor on Ray, (b) the same Learner in a bare in-process loop,
       (c) Stable-Baselines3 TD3 with the same sizes; with the ratios a/b, a/c.

estep: the config's E-step on Ray, batched with 1 and 2 evaluators and one
       environment at a time with 2, measured side by side (alternating) on the
       same policies, next to the batched E-step in-process.
seeds: whole runs on Ray over several seeds and strategies: clustering found,
       per-task return against the optimum, env steps, wall time.
envs:  env steps/s of each custom BipedalWalker task against stock
       BipedalWalker-v3, interleaved; the lowest ratio.
atari: frames/s of a batched evaluator actor (several games at once, IQN acting
       in bfloat16 and in float32), the same Evaluator in-process, and raw
       single-environment ALE with the same preprocessing; a collector actor
       feeding a frame replay actor; bf16/float32 action agreement; IQN
       updates/s (CPU, GPU).
random: random play's mean return per task (and its standard error), episode length and env
       steps/s: the floor a learning curve is judged against.
persist: what the exact-resume defaults cost: env steps/s of M-steps with the replay on
       disk and collectors in fixed order against neither, the wait for the disk, and
       bytes on disk per env step.

One module per benchmark; each exposes the function `emcluster bench WHAT` calls with its parsed
arguments (an exit code).
"""

from emcluster_dist.bench.estep import estep
from emcluster_dist.bench.seeds import seeds
from emcluster_dist.bench.learner import learner
from emcluster_dist.bench.atari import atari
from emcluster_dist.bench.plan import plan
from emcluster_dist.bench.envs import envs
from emcluster_dist.bench.colocation import colocation
from emcluster_dist.bench.minatar import minatar
from emcluster_dist.bench.walker import walker
from emcluster_dist.bench.persist import persist
from emcluster_dist.bench.random_play import random_play

__all__ = ["estep", "seeds", "learner", "atari", "plan", "envs", "colocation", "minatar", "walker", "persist", "random_play"]
