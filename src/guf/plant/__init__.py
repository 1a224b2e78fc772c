"""The flapping fly: morphology, wing kinematics, aerodynamics, rigid-body dynamics, air, the plant."""
