# IMAGINE on the Playground for the RL Baselines3 Zoo (python -m sb3_imagine.zoo train --algo imagine_ddpg ...).
# ImagineDDPG's defaults are the reference's schedule (its docstring lists them: batch 1,536, 2 episodes per env
# between rounds of 50 gradient steps, one polyak update per round, gamma 0.98, Adam 1e-3), and its replay buffer
# is ImagineReplayBuffer; LearnedRewardCallback's defaults are the paper's loop (CGH imagination from episode 6,000).
# None of them is repeated here, and no value goes through the zoo's eval. To change the callback's, give it keyword
# arguments: "- sb3_imagine.LearnedRewardCallback: {imagination_onset: 431}".
# Units: the zoo counts n_timesteps in env steps (an episode is 50 steps: 100,200 episodes, the paper's budget, are
# 5,010,000 steps); LearnedRewardCallback counts its onset and frequencies in episodes, all envs together.
Playground-v1:
  n_envs: 6
  n_timesteps: 5010000
  policy: ImaginePolicy
  callback:
    - sb3_imagine.LearnedRewardCallback
