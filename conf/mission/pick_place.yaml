# Paper "Experimental Scenario": pick at A, place at B (aermani.control.mission.MissionConfig, the same defaults).
# Other paths: mission=circle, mission=vertical_eight; a release in flight: mission.release_at=0.5.
name: pick_place        # the mission kind (control.mission.MISSIONS)
path: lemniscate        # lemniscate (the paper) | vertical_eight | circle  (control.mission.PATHS)
speed: 0.5              # average speed along each path segment [m/s]; the closed-loop cells override it
altitude: 1.5
point_A: [1.0, 1.0]     # B is the mirror image (-1, -1)
start_z: null           # null: the simulator's rest height (sim.vehicle.gear_height)
yaw_deg: 0.0
arm_tucked_deg: [0.0, 90.0]
arm_grasp_deg: [50.0, 50.0]
arm_release_deg: [-50.0, -50.0]
ground_s: 1.0           # on the ground first: the predictor's buffer fills before lift-off
takeoff_speed: 0.5
arm_move_s: 2.0
dwell_s: 1.0
ramp_fraction: 0.2      # speed ramps per path segment; 0.2 minimizes the peak acceleration (1.0 m/s: 5.4 m/s^2;
                        # 0.4: 9.4 m/s^2 > g tan(35 deg), the controller's tilt limit: 3/10 failures at 500 g)
end_rest_s: 1.0
return_and_land: true
release_at: 1.0         # fraction of the carry path's arc length where the payload detaches; 1.0: hovering at B
truncate_after: null
