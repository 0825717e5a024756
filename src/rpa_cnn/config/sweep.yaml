# The one-at-a-time parameter study of thesis chapter 5 (the built-in default of `sweep`).
#   ./rpa run rpa_cnn sweep DATA_DIR --out runs/sweep --config src/rpa_cnn/config/sweep.yaml
# Any ModelConfig knob (filter_size, filters, input_size, pool_size, depth, dense, dropout,
# batch_norm, channels) or TrainConfig option (epochs, batch_size, lr, optimizer, augment,
# early_stop_gain, steps_per_epoch, weight_decay, normalise, ...) may appear in the baseline
# or in a variant. `thesis:` is Table 5.7's reported effect, shown beside the measured one.
repeats: 3          # training runs per configuration, seeds seed, seed+1, ...
seed: 0
spread: std         # std: mean +- sample std; minmax: mean +- half the range (band = min..max)

baseline:           # Table 5.5 (keys left out keep these values)
  filter_size: 3
  filters: 32
  input_size: 32
  pool_size: 2
  batch_size: 16
  epochs: 10

variants:           # Table 5.6: one change each against the baseline
  filter_4x4: {filter_size: 4, thesis: negative}
  filters_64: {filters: 64, thesis: positive}
  input_64:   {input_size: 64, thesis: positive}
  pool_4x4:   {pool_size: 4, thesis: negative}
  batch_32:   {batch_size: 32, thesis: negligible}

data_size:          # --data-size: training images per class (validation set fixed)
  sizes: [50, 100, 250, 500, 1000]
