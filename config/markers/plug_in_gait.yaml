# Vicon Plug-in Gait, full body (Plug-in Gait Reference Guide; 35 markers as labelled by Vicon Nexus).
# Joint centres as Plug-in Gait computes them (core/regressions.py):
#   hip   - Davis et al. (1991) regression in the pelvis frame of LASI/RASI/LPSI/RPSI (davis_hip);
#   knee  - chord function of HJC, THI (wand) and KNE, offset knee_width/2 + marker radius (pig_knee);
#   ankle - chord function of KJC, TIB (wand) and ANK, offset ankle_width/2 + marker radius (pig_ankle).
# On the btkdata_pig trials these reproduce Vicon's own LFEP/LFEO/LTIO outputs to <= 1.3 mm.
# Foot = HEE -> TOE (de Leva's foot is heel -> toe tip; TOE sits on the 2nd metatarsal head).
# HAT = mid-hip (mean of the hip joint centres) -> mid-shoulder (mean of LSHO/RSHO), as in sagittal14, so
# that the de Leva HAT COM fraction (0.641 / 0.691 of hip -> shoulder, core/anthropometry.py) applies. The head
# (LFHD/RFHD/LBHD/RBHD), C7, T10, CLAV, STRN, RBAK and arm markers are carried in the point cloud but not
# needed by the 7-segment model (they may be missing freely).
# Subject measurements (subject_measurements.*, m): leg_length_l_m, leg_length_r_m, inter_asis_m,
# asis_trochanter_l_m/_r_m, knee_width_l_m/_r_m, ankle_width_l_m/_r_m, marker_diameter_m; ballistic-import
# writes them from the C3D PROCESSING group; defaults when absent are documented in core/regressions.py.
/**:
  ros__parameters:
    markers:
      set_name: plug_in_gait
      names: [LFHD, RFHD, LBHD, RBHD, C7, T10, CLAV, STRN, RBAK,
              LSHO, LELB, LWRA, LWRB, LFIN, RSHO, RELB, RWRA, RWRB, RFIN,
              LASI, RASI, LPSI, RPSI,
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
        mid_shoulder: "mean(LSHO, RSHO)"
      segments:           # [origin, end]; COM = origin + com_fraction * (end - origin)
        hat: [mid_hip, mid_shoulder]
        thigh_l: [hip_l, knee_l]
        shank_l: [knee_l, ankle_l]
        foot_l: [heel_l, toe_l]
        thigh_r: [hip_r, knee_r]
        shank_r: [knee_r, ankle_r]
        foot_r: [heel_r, toe_r]
