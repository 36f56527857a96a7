"""The measurement channels of the sensor suite (seed §2.3), in log order."""

MEASUREMENT_CHANNELS = (
    "t_s", "speed_mps", "vel_lat_mps", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2",
    "yaw_rate_radps", "roll_rad", "pitch_rad", "yaw_rad", "rtk_x_m", "rtk_y_m", "rtk_z_m",
    "steer_cylinder_m", "steer_rad", "cylinder_output_m", "bellows_fl_m", "bellows_fr_m",
    "bellows_rl_m", "bellows_rr_m", "tank_fill", "boom_tip_left_m", "boom_tip_right_m",
)
