"""Drop-in use of psta's controllers in other simulators, through the public API only.

``psta.integrations.rotorpy``  a controller with rotorpy's interface, built from its ``quad_params``
``psta.integrations.mujoco``   fly any MuJoCo model of a multirotor (free joint, thrust actuators)
"""
