# The simulated aerial manipulator (docs/design.md §2-3): a quadrotor with a 2-joint arm, chi in R^8.
# Schema: aermani.vehicle.VehicleConfig (derived widths: aermani.vehicle.Vehicle). The simulator and controllers fly
# this vehicle only. No actuation here: the simulator's rotors, motors and arm servos are conf/sim/default.yaml.
defaults:
  - _schema
  - _self_
name: arm
joint_names: [alpha1, alpha2]   # arm joint angles [rad]
# Diagonal of the nominal inertia Mbar in H = tau - Mbar chi_ddot (paper eq. 4 and Table III):
# x, y, z [kg], roll, pitch, yaw [kg m^2], alpha1, alpha2 [kg m^2]
mbar: [2.0, 2.0, 2.0, 0.02, 0.02, 0.02, 0.05, 0.05]
