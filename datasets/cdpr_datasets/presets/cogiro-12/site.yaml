hall_min: [-13.0, -11.0, 0.0]
hall_max: [13.0, 11.0, 12.0]
posts:
- centre_xy: [-7.7684500000000005, -5.743250000000001]
  size: [0.3, 0.3]
  height: 6.2
- centre_xy: [-7.69685, 5.78465]
  size: [0.3, 0.3]
  height: 6.2
- centre_xy: [7.8303, 5.680499999999999]
  size: [0.3, 0.3]
  height: 6.2
- centre_xy: [7.75345, -5.84405]
  size: [0.3, 0.3]
  height: 6.2
platform_box_min: [-0.51, -0.5, 0.0]
platform_box_max: [0.51, 0.5, 1.0]
light_dir_base: [0.3, 0.2, 1.0]
