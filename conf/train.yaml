# Train the MT-LfD network (docs/training.md).
#   python train.py                                   # the defaults below
#   python train.py fusion=concat aux=none encoder=small_cnn trainer.max_steps=200
#   python train.py --cfg job                         # print the composed config
#   python train.py -m fusion=attention,concat aux=full,none seed=0,1,2   # the paper's ablation grid
defaults:
  - _self_
  - data: default
  - sim: default
  - encoder: resnet50
  - fusion: attention
  - aux: full
  - optimizer: adam  # _target_ groups (infrastructure): conf/optimizer/, conf/scheduler/
  - scheduler: step
  - trainer: default
  - logger: csv
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null
  - debug: null
  - optional local: default

task_name: train
seed: 0
# resume: "last" = <run folder>/checkpoints/last.ckpt when it exists (fresh start otherwise), or a .ckpt path.
# Resume a killed run in place: python train.py <same overrides> hydra.run.dir=<its folder> ckpt_path=last
ckpt_path: null
# start from the network weights of another run's checkpoint (fine-tuning; DAgger's iterations), a .ckpt path
init_weights: null
# returned by main() for hyper-parameter sweepers
optimized_metric: val/control_mse

model:
  history: ${data.history}  # frames per window (5 history + current); encoder in_channels = 3 * history
  encoder: ${encoder}
  fusion: ${fusion}
  feature_dim: 512  # encoder output is projected to this width before fusion
  channels_last: false  # true on GPUs for faster convolutions
  compile: false  # torch.compile the network for training (trainer=gpu sets both; benchmarks/gpu_train.py)
  # what the control head reads (docs/training.md, "The control path"): features (the paper's diagram)
  # | predictions (only the predicted affordances, presence, primitives, speed, command) | both
  # | split (steer on the features, throttle and brake on the predictions)
  control_input: features
  residual_width: 32  # control_input=both: width of the narrow feature residual beside the predictions
  residual_dropout: 0.5  # control_input=both: dropout on that residual
  aux_detach: false  # stop-gradient where the network's own predictions enter the control path
  # control_input=predictions|both: the control head also reads the brake the expert's IDM asks for on
  # the predicted lead / red stop line (mtlfd.models.idm_prior; experiments/brake_causes)
  idm_prior: false
  # the heads on the predictions (predictions, both, the split pedals) read the primitive probabilities
  # too; false: the scene's affordances only (the primitives are the expert's decisions, not the scene)
  control_primitives: true
  teacher_forcing: 0.0  # share of training samples whose control path reads noisy labels instead
  labels: stop_go  # affordances trained and read by the controls: paper (Table 1's 13) | stop_go (+ 9)
  aux_speed_input: true  # the auxiliary heads read the ego speed beside the observation feature
  heads:
    affordances: {type: mlp, hidden: [256], dropout: 0.0}
    presence: {type: mlp, hidden: [256], dropout: 0.0}  # is each affordance's object there (null: off)
    primitives: {type: mlp, hidden: [256], dropout: 0.0}
    controls: {type: control, hidden: [256], dropout: 0.0}

