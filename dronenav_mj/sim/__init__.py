"""The MuJoCo side of the physics world: scene building and the quadrotor controller."""
