"""mtlfd: Multi-task Learning from Demonstration for end-to-end driving on highway-env.

Importing the package registers its gymnasium ids (``mtlfd/Town-v0``, ``mtlfd/TownTiny-v0``), as
``import highway_env`` does, so both of gymnasium's conventions work::

    import gymnasium as gym
    import mtlfd

    gym.register_envs(mtlfd)  # a no-op that keeps linters from dropping the import
    env = gym.make("mtlfd/Town-v0")

The registration uses a string entry point: neither highway-env nor torch is imported here, and
no plugin is loaded (each command loads plugins in its ``main()``). The package's sources are
fingerprinted here (:mod:`mtlfd.sources`), so a long job's workers refuse to run another version.
"""

from mtlfd import sources  # noqa: F401  (fingerprints the sources at import)
from mtlfd.sim.registration import register_envs

__version__ = "0.1.0"

register_envs()
