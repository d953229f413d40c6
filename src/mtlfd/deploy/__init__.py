"""Deployable policies: a checkpoint exported to ONNX or TorchScript, and the runtimes that drive it.

* :mod:`~mtlfd.deploy.export` — :class:`~mtlfd.deploy.export.DeployableNet` (raw uint8 camera
  frames in, named outputs out) and :func:`~mtlfd.deploy.export.export_checkpoint`, which writes the
  model file and its JSON spec (camera, history, names, versions).
* :mod:`~mtlfd.deploy.runtime` — :class:`~mtlfd.deploy.runtime.ExportedModel` (onnxruntime or
  ``torch.jit``) and :class:`~mtlfd.deploy.runtime.ExportedPolicy`, what ``Policy.from_export`` returns.

The walk-through is ``docs/deploy.md``.
"""
