# DAgger with the privileged expert (docs/dagger.md): behaviour cloning on the demonstrations
# (iteration 0), then iterations of policy rollouts labelled by the expert, aggregated and trained on.
#   mtlfd-dagger                                       # tiny town, small CNN, 128x72 camera
#   mtlfd-dagger dagger=drive_cpu                      # the CPU recipe (<= 60 min on 2 cores)
#   mtlfd-dagger 'dagger.beta=[1,0.5,0.25,0,0]' dagger.mode=retrain dagger.workers=4
#   mtlfd-dagger hydra.run.dir=<its folder>            # a killed run continues where it stopped
# Every train.py setting applies (encoder=, fusion=, aux=, data.sampling=, trainer.*, ...); the
# suite (suite=tiny|town) is what each iteration is scored on, closed loop.
defaults:
  - train
  - suite: tiny
  - dagger: tiny  # the recipe, conf/dagger/<name>.yaml: tiny (quickstart) | drive_cpu
  - _self_

task_name: dagger
