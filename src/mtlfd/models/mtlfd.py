"""The MT-LfD network (paper sec. 3.3), composed from ``ENCODERS``, ``FUSIONS`` and ``HEADS`` entries.

``frames -> encoder -> projection -> fusion.observe(speed, command) -> affordance + presence + primitive
heads -> fusion.auxiliary(affordance query, primitives) -> control head``. The auxiliary predictions
are not detached: the control loss trains them too, as in the paper's joint back-propagation.

What the control head reads (``model.control_input``, :data:`CONTROL_INPUTS`):

* ``features`` (default; the paper's block diagram): the auxiliary-task fusion's output, i.e. the
  observation feature re-weighted by the predictions. Uniform attention is the identity, so a model
  can ignore its predictions at no cost (measured: ground-truth predictions changed 2 of 45
  closed-loop outcomes).
* ``predictions`` (in the spirit of CAL, Sauer et al. 2018): only the predicted affordances (values *
  presence and presence), the primitive probabilities, the speed and the command. The controls can
  then only follow what the auxiliary heads see: the paper's "guided", made structural.
* ``both``: the predictions plus a narrow (``residual_width``), dropout-heavy (``residual_dropout``)
  projection of the observation feature, for what the labels do not describe (e.g. the lane's
  curvature for steering).
* ``split``: a longitudinal path of its own. The steer comes from the control head on ``features``;
  throttle and brake from a second head of the same config (``pedal_head``, its steer output unused)
  that reads only the predictions, as ``predictions`` does. With ``aux_detach`` the pedal loss then
  reaches neither the auxiliary heads nor the shared trunk, so a change to how the car brakes cannot
  cost its steering (measured: the pedal levers that worked offline lost the road closed loop).
  Overrides (teacher forcing, interventions) reach only the pedal head: the steer path always reads
  the network's own predictions, so it is trained on what it reads when it drives.

``idm_prior`` (with ``predictions``, ``both`` or ``split``, the ``stop_go`` labels and the presence head) adds
one more control input: the brake the expert's car-following rule asks for on the predicted lead
vehicle or red stop line (:func:`mtlfd.models.idm_prior.idm_prior_brake`).

``control_primitives`` (default true): the heads on the predictions (``predictions``, ``both``, the
``split`` pedals) read the primitive probabilities too. The primitives are the expert's own
decisions (``speed_up``, ``halt``), not the scene: a head that reads them can copy a predicted
decision and ignore the lights and the lead (measured on ``split``: fed the true primitives alone, it
goes at a green line on 0.83 of unseen windows against its own 0.58; fed the true lights, stop line,
lead, junction or pedestrians, 0.58 each). With false, the pedals must be a function of the scene.

``labels`` picks the affordances the model is trained on (``names.LABEL_SETS``: ``paper`` = the
paper's 13, ``stop_go`` = those and the stop-and-go labels): every affordance is predicted, but only
the chosen ones are supervised and reach the control path. ``aux_speed_input`` feeds the ego speed
to the auxiliary heads beside the observation feature (a closing speed or a braking distance needs it).

``aux_detach`` puts a stop-gradient where the network's own predictions enter the control path, so
the control loss does not reshape the auxiliary heads. Teacher forcing (``teacher_forcing``, used by
:class:`~mtlfd.training.module.MTLfDModule`) feeds noisy labels instead of predictions to the control
path through ``aux_override`` with ``override_rows``.

Two optional heads:

* ``presence`` (on in ``conf/train.yaml``): one logit per affordance, "is its object there"
  (trained against ``affordance_mask``). With it the affordance query of the auxiliary stage is
  ``[values * presence, presence]`` (26 wide), so an absent object's capped or arbitrary value does
  not drive the controls, and "nothing there" is never read as "something at 0 m".
* ``speed`` (off by default; CILRS, Codevilla et al. 2019): the current speed predicted from the
  image feature alone, before speed is fused in — a regulariser against the inertia problem of
  behaviour cloning. Switched on by the loss weight ``aux.speed > 0`` (the LightningModule then
  adds the head to the model config it saves), never by itself.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from mtlfd import names
from mtlfd.models.idm_prior import PRIOR_AFFORDANCES, idm_prior_brake
from mtlfd.registries import ENCODERS, FUSIONS, HEADS

#: Heads used when a model config names none: one hidden layer of 256 each (``speed`` is opt-in).
DEFAULT_HEADS: dict[str, dict[str, Any]] = {
    "affordances": {"type": "mlp", "hidden": [256]},
    "presence": {"type": "mlp", "hidden": [256]},
    "primitives": {"type": "mlp", "hidden": [256]},
    "controls": {"type": "control", "hidden": [256]},
}
#: Every head a model config may name (``presence`` and ``speed`` optional).
HEAD_NAMES: tuple[str, ...] = ("affordances", "presence", "primitives", "controls", "speed")
#: What the control head may read (``model.control_input``; see the module docstring).
CONTROL_INPUTS: tuple[str, ...] = ("features", "predictions", "both", "split")
#: Defaults of the ``both`` control input's feature residual: width and dropout.
RESIDUAL_WIDTH, RESIDUAL_DROPOUT = 32, 0.5
#: Keys of ``aux_override`` (see :meth:`MTLfDNet.forward`).
OVERRIDE_KEYS: tuple[str, ...] = ("affordances", "presence", "primitives")
#: ImageNet statistics, so a locally loaded torchvision stem sees the inputs it was trained on.
_MEAN, _STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)
_EPS = 1e-4  # probabilities are clamped to [eps, 1 - eps] before a logit


class MTLfDNet(nn.Module):
    """Stacked frames + speed + command -> controls, affordances, primitive logits, attention weights.

    Args:
        encoder: an ``ENCODERS`` module with ``in_channels`` (= 3 * history) and ``out_dim``.
        fusion: a :class:`~mtlfd.models.fusion.base.Fusion` built for ``feature_dim``.
        heads: ``affordances``, ``primitives`` and ``controls`` head modules, optionally ``presence``
            (13 logits, from the observation feature) and ``speed`` (1 value, from the image feature).
        feature_dim: width the encoder output is projected to before fusion.
        channels_last: feed the encoder channels-last tensors (faster convolutions on GPUs).
        control_input: one of :data:`CONTROL_INPUTS` (what the control head reads).
        residual: the ``both`` input's feature residual (obs feature -> narrow vector), else ``None``.
        aux_detach: stop the control loss's gradient at the network's own predictions.
        labels: the affordances the model is trained on and the control path reads (a
            ``names.LABEL_SETS`` key); the others are zeroed on their way to the control path.
        aux_speed_input: the auxiliary heads read the scaled ego speed beside the observation feature.
        idm_prior: the control head (``split``: the pedal head) also reads
            :func:`~mtlfd.models.idm_prior.idm_prior_brake` of the predictions (needs ``control_input``
            other than ``features`` and the presence head).
        pedal_head: ``split``'s throttle-and-brake head on the predictions, else ``None``.
        control_primitives: the heads on the predictions read the primitive probabilities too.
    """

    def __init__(
        self,
        encoder: nn.Module,
        fusion: nn.Module,
        heads: Mapping[str, nn.Module],
        feature_dim: int,
        channels_last: bool = False,
        control_input: str = "features",
        residual: nn.Module | None = None,
        aux_detach: bool = False,
        labels: str = "paper",
        aux_speed_input: bool = False,
        idm_prior: bool = False,
        pedal_head: nn.Module | None = None,
        control_primitives: bool = True,
    ) -> None:
        super().__init__()
        if control_input not in CONTROL_INPUTS:
            raise ValueError(
                f"model.control_input={control_input!r} is not one of {', '.join(CONTROL_INPUTS)}"
            )
        if (residual is not None) != (control_input == "both"):
            raise ValueError("a feature residual is used by control_input='both' and only by it")
        if (pedal_head is not None) != (control_input == "split"):
            raise ValueError("a pedal head is used by control_input='split' and only by it")
        self.pedal_head = pedal_head
        self.control_input = control_input
        self.residual = residual
        self.aux_detach = aux_detach
        self.aux_speed_input = aux_speed_input
        if idm_prior and (control_input == "features" or heads.get("presence") is None):
            raise ValueError(
                "model.idm_prior needs control_input=predictions, both or split and the presence head"
            )
        self.idm_prior = idm_prior
        self.control_primitives = control_primitives
        self.register_buffer("label_columns", label_columns(labels), persistent=False)
        self.encoder = encoder
        self.project = nn.Sequential(nn.Linear(encoder.out_dim, feature_dim), nn.ReLU(inplace=True))
        self.fusion = fusion
        self.affordance_head = heads["affordances"]
        self.primitive_head = heads["primitives"]
        self.control_head = heads["controls"]
        self.presence_head = heads.get("presence")
        self.speed_head = heads.get("speed")
        self.uses_spatial = bool(getattr(fusion, "uses_spatial", False))  # plugins may not subclass Fusion
        if self.uses_spatial and not hasattr(encoder, "forward_spatial"):
            raise ValueError(
                f"fusion {type(fusion).__name__} attends over a spatial map, but encoder "
                f"{type(encoder).__name__} has no forward_spatial(); pick an encoder that has one"
            )
        self.channels_last = channels_last
        frames = encoder.in_channels // 3
        self.register_buffer("mean", torch.tensor(_MEAN).repeat(frames).view(1, -1, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_STD).repeat(frames).view(1, -1, 1, 1), persistent=False)

    @property
    def history(self) -> int:
        """Frames per input window (history + current)."""
        return self.encoder.in_channels // 3

    def forward(
        self,
        frames: torch.Tensor,
        speed: torch.Tensor,
        command: torch.Tensor,
        aux_override: Mapping[str, torch.Tensor] | None = None,
        override_rows: torch.Tensor | None = None,
    ) -> dict[str, Any]:
        """Runs the network on one batch.

        Args:
            frames: (B, T, 3, H, W) float in [0, 1], oldest first; T must equal :attr:`history`.
            speed: (B,) m/s.
            command: (B,) int64 indices into ``names.COMMANDS``.
            aux_override: replaces what feeds the *control path* (the auxiliary-task fusion), for
                intervention tests; the returned auxiliary predictions stay the network's own. Keys
                (each optional): ``affordances`` (B, 13) normalised values, ``presence`` (B, 13) and
                ``primitives`` (B, 8) probabilities in [0, 1]. ``None`` (default) is the plain path.

        Returns:
            ``controls`` (B, 3) (steer in [-1, 1], throttle and brake in [0, 1]), ``affordances`` (B, 13)
            normalised by ``names.affordance_scales()``, ``primitive_logits`` (B, 8), ``attention``: a
            dict (``speed``, ``command``, ``affordances``, ``primitives``) of weights summing to 1 per
            sample, (B, K) over feature slots (``attention``) or (B, h, w) over the encoder grid
            (``spatial_attention``), empty for fusions without attention; with those heads also
            ``presence_logits`` (B, 13) and ``speed`` (B,) in units of ``names.SPEED_CAP_MS``.
        """
        if frames.dim() != 5 or frames.shape[1] != self.history:
            raise ValueError(f"expected frames (B, {self.history}, 3, H, W), got {tuple(frames.shape)}")
        unknown = set(aux_override or {}) - set(OVERRIDE_KEYS)
        if unknown:
            raise ValueError(
                f"unknown aux_override keys {sorted(unknown)}; valid: {', '.join(OVERRIDE_KEYS)}"
            )
        x = (frames.flatten(1, 2) - self.mean) / self.std
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        extra: dict[str, torch.Tensor] = {}
        if self.uses_spatial:
            extra["spatial"] = self.encoder.forward_spatial(x)
            pooled = extra["spatial"].mean((2, 3))
        else:
            pooled = self.encoder(x)
        feature = self.project(pooled)
        scaled_speed = (speed.float() / names.SPEED_CAP_MS).unsqueeze(1)
        obs, obs_attention = self.fusion.observe(feature, scaled_speed, command.long(), **extra)
        head_in = torch.cat([obs, scaled_speed.to(obs.dtype)], dim=1) if self.aux_speed_input else obs
        out: dict[str, Any] = {
            "affordances": self.affordance_head(head_in),
            "primitive_logits": self.primitive_head(head_in),
        }
        if self.presence_head is not None:
            out["presence_logits"] = self.presence_head(head_in)
        if self.speed_head is not None:
            out["speed"] = self.speed_head(feature).squeeze(1)
        given = self._aux_inputs(out, aux_override or {}, override_rows)
        aux_attention: dict[str, torch.Tensor] = {}
        if self.control_input in ("features", "split"):
            # split's steer path reads the own predictions, as when it drives; overrides reach the pedals
            own = self._aux_inputs(out, {}, None) if self.pedal_head is not None and aux_override else given
            values, presence, primitive_logits = own
            control_in, aux_attention = self.fusion.auxiliary(
                obs, _query(values, presence), primitive_logits, **extra
            )
        else:
            residual = None if self.residual is None else self.residual(obs)
            control_in = self._prediction_input(*given, scaled_speed, command, speed, residual)
        out["controls"] = self.control_head(control_in)
        if self.pedal_head is not None:
            pedal_in = self._prediction_input(*given, scaled_speed, command, speed)
            pedals = self.pedal_head(pedal_in)[:, 1:]
            out["controls"] = torch.cat([out["controls"][:, :1], pedals.to(out["controls"].dtype)], dim=1)
        out["attention"] = {**obs_attention, **aux_attention}
        return out

    def _prediction_input(
        self,
        values: torch.Tensor,
        presence: torch.Tensor | None,
        primitive_logits: torch.Tensor,
        scaled_speed: torch.Tensor,
        command: torch.Tensor,
        speed: torch.Tensor,
        residual: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """What a head on the predictions reads: the affordance query, the primitive probabilities, the
        scaled speed, the one-hot command, ``both``'s feature residual and, with ``idm_prior``, the prior
        brake (in that order, the one saved checkpoints were trained with); the primitives only with
        ``control_primitives``."""
        query = _query(values, presence)
        one_hot = nn.functional.one_hot(command.long(), len(names.COMMANDS)).to(query.dtype)
        primitives = [torch.sigmoid(primitive_logits)] if self.control_primitives else []
        parts = [query, *primitives, scaled_speed.to(query.dtype), one_hot]
        if residual is not None:
            parts.append(residual)
        if self.idm_prior:
            parts.append(idm_prior_brake(values, presence, speed).to(query.dtype))
        return torch.cat(parts, dim=1)

    def _aux_inputs(
        self,
        out: Mapping[str, torch.Tensor],
        override: Mapping[str, torch.Tensor],
        rows: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """The affordance values, presence probabilities (``None`` without the presence head) and
        primitive logits that feed the control path: the network's own predictions (detached with
        ``aux_detach``), replaced by ``override`` in ``rows``, with the affordances outside
        :attr:`labels` zeroed."""

        def own(key: str) -> torch.Tensor:
            return out[key].detach() if self.aux_detach else out[key]

        def pick(mine: torch.Tensor, given: torch.Tensor | None) -> torch.Tensor:
            if given is None:
                return mine
            given = given.to(mine.dtype)
            return given if rows is None else torch.where(rows.view(-1, 1), given, mine)

        keep = self.label_columns.to(out["affordances"].dtype)
        values = pick(own("affordances"), override.get("affordances")) * keep
        given_primitives = override.get("primitives")
        if given_primitives is not None:
            given_primitives = torch.logit(given_primitives.float().clamp(_EPS, 1 - _EPS))
        primitive_logits = pick(own("primitive_logits"), given_primitives)
        if self.presence_head is None:
            return values, None, primitive_logits
        presence = pick(torch.sigmoid(own("presence_logits")), override.get("presence")) * keep
        return values, presence, primitive_logits


def _query(values: torch.Tensor, presence: torch.Tensor | None) -> torch.Tensor:
    """The affordance query of the control path: ``[values * presence, presence]``, or the values
    without the presence head."""
    return values if presence is None else torch.cat([values * presence, presence], dim=1)


def _entry_class(entry: Any) -> Any:
    """The class a registry entry builds: the entry itself, or a factory's return annotation (or None)."""
    if isinstance(entry, type):
        return entry
    try:
        return typing.get_type_hints(entry).get("return")
    except (NameError, TypeError):
        return None


def _active_heads(cfg: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    """The model's head configs (:data:`DEFAULT_HEADS` when none are named); ``null`` entries drop a head."""
    heads = cfg.get("heads") or DEFAULT_HEADS
    return {name: head for name, head in heads.items() if head}


def check_model_config(cfg: Mapping[str, Any]) -> None:
    """Checks a model config without building anything (so bad input fails before any work).

    Raises:
        RegistryError: an unknown encoder, fusion or head name (listing the valid ones).
        ValueError: a history below 1, an encoder ``in_channels`` that is not 3 * history, a spatial
            fusion with an encoder that has no spatial map, a required head set to null, an unknown
            ``control_input``, a residual width below 1, a dropout or teacher-forcing probability
            outside [0, 1].
    """
    history = int(cfg["history"])
    if history < 1:
        raise ValueError(f"model history must be >= 1 frame, got {history}")
    _check_control_path(cfg)
    encoder = _entry_class(ENCODERS.get(cfg["encoder"]["type"]))
    fusion = _entry_class(FUSIONS.get(cfg["fusion"]["type"]))
    if (
        getattr(fusion, "uses_spatial", False)
        and encoder is not None
        and not hasattr(encoder, "forward_spatial")
    ):
        raise ValueError(
            f"fusion={cfg['fusion']['type']} attends over the encoder's spatial map, but "
            f"encoder={cfg['encoder']['type']} has no forward_spatial(); pick another encoder or fusion"
        )
    heads = _active_heads(cfg)
    unknown = set(heads) - set(HEAD_NAMES)
    if unknown:
        raise ValueError(f"unknown model.heads {sorted(unknown)}; valid: {', '.join(HEAD_NAMES)}")
    for name in ("affordances", "primitives", "controls"):
        if name not in heads:
            raise ValueError(f"model.heads.{name} is required; only presence and speed can be null")
    for head in heads.values():
        HEADS.get(head["type"])
    declared = cfg["encoder"].get("in_channels")
    if declared is not None and int(declared) != 3 * history:
        raise ValueError(
            f"encoder in_channels={declared} does not match history={history} RGB frames "
            f"(needs {3 * history}); set encoder.in_channels=null or data.history={int(declared) // 3}"
        )


def label_columns(labels: str) -> torch.Tensor:
    """(A,) bool: which of ``names.AFFORDANCES`` the label set ``labels`` trains.

    Raises:
        ValueError: an unknown label set (listing the valid ones).
    """
    if labels not in names.LABEL_SETS:
        raise ValueError(f"model.labels={labels!r} is not one of {', '.join(names.LABEL_SETS)}")
    chosen = set(names.LABEL_SETS[labels])
    return torch.tensor([name in chosen for name in names.AFFORDANCES])


def _check_control_path(cfg: Mapping[str, Any]) -> None:
    """The control-path keys of a model config (see :func:`check_model_config`)."""
    label_columns(cfg.get("labels", "paper"))
    control_input = cfg.get("control_input", "features")
    if control_input not in CONTROL_INPUTS:
        raise ValueError(f"model.control_input={control_input!r} is not one of {', '.join(CONTROL_INPUTS)}")
    if int(cfg.get("residual_width", RESIDUAL_WIDTH)) < 1:
        raise ValueError(f"model.residual_width must be >= 1, got {cfg.get('residual_width')}")
    for key, default in (("residual_dropout", RESIDUAL_DROPOUT), ("teacher_forcing", 0.0)):
        if not 0.0 <= float(cfg.get(key, default)) <= 1.0:
            raise ValueError(f"model.{key} is a probability in [0, 1], got {cfg.get(key)}")
    if cfg.get("idm_prior", False):
        _check_idm_prior(cfg, control_input)


def _check_idm_prior(cfg: Mapping[str, Any], control_input: str) -> None:
    """``model.idm_prior`` reads predicted affordances through the presence head, from the stop-go set."""
    problems = []
    if control_input == "features":
        problems.append("control_input=predictions, both or split (it is features)")
    if "presence" not in _active_heads(cfg):
        problems.append("the presence head (model.heads.presence is null)")
    labels = cfg.get("labels", "paper")
    if not set(PRIOR_AFFORDANCES) <= set(names.LABEL_SETS[labels]):
        problems.append(f"model.labels=stop_go (it is {labels}: no stop-line or light labels)")
    if problems:
        raise ValueError(f"model.idm_prior=true needs {' and '.join(problems)}")


def build_network(cfg: Mapping[str, Any]) -> MTLfDNet:
    """Builds the network from a plain model config.

    Args:
        cfg: ``history`` (frames per window), ``encoder`` and ``fusion`` (``{"type": name, ...}``),
            optional ``heads`` (``affordances``/``primitives``/``controls`` and the optional
            ``presence``/``speed`` -> ``{"type": ...}`` or null, default :data:`DEFAULT_HEADS`),
            ``feature_dim`` (default 512), ``channels_last``, the control path's ``control_input``
            (default ``features``), ``residual_width`` / ``residual_dropout`` (``both`` only) and
            ``aux_detach`` (``teacher_forcing`` is read by the LightningModule), ``labels`` (default
            ``paper``), ``aux_speed_input`` and ``idm_prior`` (default false), ``control_primitives``
            (default true). A saved config without
            ``presence`` / ``speed`` or these keys builds the network it was trained with.

    Returns:
        An :class:`MTLfDNet`; its output contract is :meth:`MTLfDNet.forward`.
    """
    check_model_config(cfg)
    history = int(cfg["history"])
    encoder_cfg = {k: v for k, v in cfg["encoder"].items() if k != "in_channels"}
    encoder = ENCODERS.build(encoder_cfg, in_channels=3 * history)
    feature_dim = int(cfg.get("feature_dim", 512))
    heads_cfg = _active_heads(cfg)
    n_aff = len(names.AFFORDANCES)
    fusion_extra = {}
    if getattr(_entry_class(FUSIONS.get(cfg["fusion"]["type"])), "uses_spatial", False):
        fusion_extra["spatial_dim"] = int(encoder.spatial_dim)
    fusion = FUSIONS.build(
        cfg["fusion"],
        feature_dim=feature_dim,
        num_commands=len(names.COMMANDS),
        num_affordances=2 * n_aff if "presence" in heads_cfg else n_aff,
        num_primitives=len(names.PRIMITIVES),
        **fusion_extra,
    )
    control_input = cfg.get("control_input", "features")
    residual = None
    if control_input == "both":
        width = int(cfg.get("residual_width", RESIDUAL_WIDTH))
        dropout = float(cfg.get("residual_dropout", RESIDUAL_DROPOUT))
        residual = nn.Sequential(nn.Linear(fusion.obs_dim, width), nn.ReLU(), nn.Dropout(dropout))
    aux_speed_input = bool(cfg.get("aux_speed_input", False))
    aux_in = fusion.obs_dim + int(aux_speed_input)
    control_primitives = bool(cfg.get("control_primitives", True))
    prediction_width = _prediction_width("presence" in heads_cfg, control_primitives) + int(
        bool(cfg.get("idm_prior", False))
    )
    sizes = {
        "affordances": (aux_in, n_aff),
        "presence": (aux_in, n_aff),
        "primitives": (aux_in, len(names.PRIMITIVES)),
        "controls": (_control_width(control_input, fusion, prediction_width, residual), len(names.CONTROLS)),
        "speed": (feature_dim, 1),
    }
    heads = {
        name: HEADS.build(head, in_dim=sizes[name][0], out_dim=sizes[name][1])
        for name, head in heads_cfg.items()
    }
    pedal_head = None
    if control_input == "split":
        pedal_head = HEADS.build(heads_cfg["controls"], in_dim=prediction_width, out_dim=len(names.CONTROLS))
    return MTLfDNet(
        encoder,
        fusion,
        heads,
        feature_dim,
        bool(cfg.get("channels_last", False)),
        control_input=control_input,
        residual=residual,
        aux_detach=bool(cfg.get("aux_detach", False)),
        labels=cfg.get("labels", "paper"),
        aux_speed_input=aux_speed_input,
        idm_prior=bool(cfg.get("idm_prior", False)),
        pedal_head=pedal_head,
        control_primitives=control_primitives,
    )


def _prediction_width(presence: bool, primitives: bool = True) -> int:
    """Width of :meth:`MTLfDNet._prediction_input` without the prior: the affordances (x2 with
    presence), the primitives (with ``primitives``), the speed and the one-hot command."""
    n_aff = len(names.AFFORDANCES) * (2 if presence else 1)
    return n_aff + (len(names.PRIMITIVES) if primitives else 0) + 1 + len(names.COMMANDS)


def _control_width(
    control_input: str, fusion: nn.Module, prediction_width: int, residual: nn.Module | None
) -> int:
    """The control head's input width: the fusion's ``control_dim`` for ``features`` and ``split``;
    else ``prediction_width``, plus the residual's width for ``both``."""
    if control_input in ("features", "split"):
        return int(fusion.control_dim)
    return prediction_width + (residual[0].out_features if residual is not None else 0)


def count_parameters(net: nn.Module) -> dict[str, int]:
    """Trainable parameters of an :class:`MTLfDNet` by part (``encoder``, ``project``, ``fusion``,
    ``heads``) and in ``total``, to compare variants at equal capacity."""

    def count(module: nn.Module | None) -> int:
        return 0 if module is None else sum(p.numel() for p in module.parameters() if p.requires_grad)

    parts = {"encoder": count(net.encoder), "project": count(net.project), "fusion": count(net.fusion)}
    parts["heads"] = count(net) - sum(parts.values())
    parts["total"] = count(net)
    return parts
