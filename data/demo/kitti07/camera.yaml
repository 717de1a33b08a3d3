%YAML:1.0
# ORB-SLAM3 settings format. KITTI odometry sequence 07, camera 0 (left gray), from calib.txt P0.
File.version: "1.0"
Camera.type: "PinHole"
Camera.fx: 707.0912
Camera.fy: 707.0912
Camera.cx: 601.8873
Camera.cy: 183.1104
Camera.k1: 0.0
Camera.k2: 0.0
Camera.p1: 0.0
Camera.p2: 0.0
Camera.width: 1226
Camera.height: 370
Camera.fps: 10
