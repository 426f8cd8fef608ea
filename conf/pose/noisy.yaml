# The ground-truth pose plus Gaussian noise at every estimate (the paper's Table 3: 0.1 / 0.3 / 0.5 m).
name: noisy
noise_std: 0.1        # metres, on x and on y
yaw_noise_std: 0.0    # radians
seed: ${seed}         # the run's seed: the noise of each episode is drawn from (seed, episode)
