"""Every registry of mtlfd in one place, one per extension point.

A registry here is empty until the module that fills it is imported; :func:`mtlfd.plugins.load_all`
imports the built-ins and then the plugins. The YAML option file name equals the registry key:
``conf/<group>/<key>.yaml`` for the groups listed in :data:`CONFIG_GROUPS`.
"""

from __future__ import annotations

from mtlfd.registry import Registry

# models
ENCODERS: Registry = Registry("encoder")  # (in_channels) -> nn.Module with .out_dim
FUSIONS: Registry = Registry("fusion")  # observation/auxiliary fusion blocks
HEADS: Registry = Registry("head")  # affordance / primitive / control heads
AUX_PRESETS: Registry = Registry("aux preset")  # loss weight presets (alpha, beta)
# simulator
TOWNS: Registry = Registry("town")
EXPERTS: Registry = Registry("expert")
SENSORS: Registry = Registry("sensor")
# data
ANNOTATORS: Registry = Registry("annotator")
AUGMENTATIONS: Registry = Registry("augmentation")
# evaluation
SUITES: Registry = Registry("benchmark suite")
# artifact kind -> its runtime (``load(path, device)``, ``read_data_spec(path)``); mtlfd.deploy adds
# ``export``, so eval drives exports without importing the layer above it
POLICY_RUNTIMES: Registry = Registry("policy runtime")

#: config group -> the registry its option files name.
CONFIG_GROUPS: dict[str, Registry] = {
    "encoder": ENCODERS,
    "fusion": FUSIONS,
    "aux": AUX_PRESETS,
    "suite": SUITES,
}

#: modules that register the built-in components (imported lazily: sim never pulls torch and back).
BUILTIN_MODULES: dict[str, tuple[str, ...]] = {
    "models": ("mtlfd.models.encoders", "mtlfd.models.fusion", "mtlfd.models.heads", "mtlfd.training.losses"),
    "sim": ("mtlfd.sim.town", "mtlfd.sim.expert", "mtlfd.sim.human", "mtlfd.sim.sensors"),
    "data": ("mtlfd.data.annotators", "mtlfd.data.augment"),
    "eval": ("mtlfd.eval.suites",),
    "deploy": ("mtlfd.deploy.runtime",),
}
