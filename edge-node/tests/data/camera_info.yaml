image_width: 1280
image_height: 720
camera_name: cam1
camera_matrix:
  rows: 3
  cols: 3
  data: [1452.31, 0, 641.87, 0, 1449.06, 358.42, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1213, 0.0518, 0.00042, -0.00031, -0.0087]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [1398.52, 0, 640.93, 0, 0, 1421.77, 357.11, 0, 0, 0, 1, 0]
