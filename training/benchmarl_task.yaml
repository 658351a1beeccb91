# An asv-envs BenchMARL task config (flat keys; see asv_envs/adapters/benchmarl_task.py):
#   AsvTask.FORMATION_RESIDUAL.get_from_yaml("training/benchmarl_task.yaml")
# Keys left out take the task's defaults (default_config); every other key is an env keyword argument.
max_cycles: 500            # [agent steps] episode length (null: the scenario's duration)
scenario: peng2020-saturated
residual: true
residual_scale: 0.3
sensor_noise: [0.01, 0.005]  # [m, rad] pose measurement noise
