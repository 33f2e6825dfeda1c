# Vicon Plug-in Gait, lower body only (16 markers, as labelled by Vicon Nexus): no trunk markers.
# Joint centres as in plug_in_gait.yaml (core/regressions.py): Davis (1991) hips from LASI/RASI/LPSI/RPSI,
# knee and ankle by Plug-in Gait's chord function (KNE + THI, ANK + TIB); foot HEE -> TOE.
# HAT APPROXIMATION (flagged in every output: markers.approximations): with no trunk markers the HAT runs
# from the mid-hip straight up (lab z) by the trunk length, trunk_top(mid_hip): subject_measurements.
# trunk_length_m, else 0.575 x mean leg length, else 0.52 m (ratios measured on the btkdata_pig full-body
# trials; see core/regressions.py). The HAT COM then sits the table's fraction of that length above the mid-hip, exactly
# above it horizontally: trunk lean is not seen, so the horizontal COM is less accurate than with the
# full-body set (figures in the README).
/**:
  ros__parameters:
    markers:
      set_name: plug_in_gait_lower
      names: [LASI, RASI, LPSI, RPSI,
              LTHI, LKNE, LTIB, LANK, LHEE, LTOE,
              RTHI, RKNE, RTIB, RANK, RHEE, RTOE]
      points:
        hip_l: "davis_hip(LASI, RASI, LPSI, RPSI, left)"
        hip_r: "davis_hip(LASI, RASI, LPSI, RPSI, right)"
        knee_l: "pig_knee(hip_l, LTHI, LKNE, left)"
        knee_r: "pig_knee(hip_r, RTHI, RKNE, right)"
        ankle_l: "pig_ankle(knee_l, LTIB, LANK, left)"
        ankle_r: "pig_ankle(knee_r, RTIB, RANK, right)"
        heel_l: LHEE
        toe_l: LTOE
        heel_r: RHEE
        toe_r: RTOE
        mid_hip: "mean(hip_l, hip_r)"
        hat_top: "trunk_top(mid_hip)"
      segments:           # [origin, end]; COM = origin + com_fraction * (end - origin)
        hat: [mid_hip, hat_top]
        thigh_l: [hip_l, knee_l]
        shank_l: [knee_l, ankle_l]
        foot_l: [heel_l, toe_l]
        thigh_r: [hip_r, knee_r]
        shank_r: [knee_r, ankle_r]
        foot_r: [heel_r, toe_r]
      approximations: [hat]
