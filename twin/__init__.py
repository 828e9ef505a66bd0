"""Everything SAPIEN: the robot and its track drive, the depth camera, the world builder and the Gymnasium env.

Importing this package registers the Gymnasium id ``TrackedNav-v0``; SAPIEN itself loads only when a
world is built.
"""

from gymnasium.envs.registration import register, registry

ENV_ID = "TrackedNav-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="twin.env:TrackedNavEnv")
