# ballistic-import of PiG_Motion-FlatFoot-Full.c3d: ROS 2 params file for ballistic-convert / the nodes.
# Bag: vicon_pig_walk (mcap); marker set plug_in_gait; events.source auto.
/**:
  ros__parameters:
    subject_id: BELT_C
    body_mass_kg: 47.5
    height_m: 1.505
    marker_set: plug_in_gait
    topics:
      load_left: [/gait/load/left]
      load_right: [/gait/load/right]
    events: {source: auto}
    subject_measurements: {ankle_width_l_m: 0.055, ankle_width_r_m: 0.055, asis_trochanter_l_m: 0.05448,
      asis_trochanter_r_m: 0.05448, inter_asis_m: 0.199902, knee_width_l_m: 0.105,
      knee_width_r_m: 0.105, leg_length_l_m: 0.8, leg_length_r_m: 0.8}
