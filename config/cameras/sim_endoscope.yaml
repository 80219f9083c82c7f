%YAML:1.0
---
# needlepick stereo calibration. E = left camera, F = right camera; R, T as cv::stereoCalibrate:
# p_F = R*p_E + T (metres). K in pixels, D in OpenCV order (k1 k2 p1 p2 k3).
#
# Nominal simulated endoscope: 640x480 per eye; fx = 500 px gives a horizontal field of
# view of 2*atan(320/500) = 65.2 deg, within the 60-70 deg of stereo laparoscopes and putting a
# 26 mm needle at the ~80 mm working distance across ~160 px. Baseline 5.5 mm, with small
# differences between the eyes (focal length, principal point, distortion, 0.37 deg relative
# rotation) as a real rig has, so that nothing downstream silently assumes an ideal rectified pair.
# The pipeline's simulated default config is meant to use the output of `calibrate simulate`
# instead; this file is the renderer-independent nominal model and the test fixture.
image_size: [ 640, 480 ]
K1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 3.1950000000000000e+02, 0., 500.,
       2.3950000000000000e+02, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -8.0000000000000002e-02, 2.9999999999999999e-02,
       5.0000000000000001e-04, -2.9999999999999997e-04, 0. ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 502., 0., 322., 0., 5.0150000000000000e+02, 241., 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -7.4999999999999997e-02, 2.5000000000000001e-02,
       -4.0000000000000002e-04, 2.0000000000000001e-04, 0. ]
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.9998150006320818e-01, -1.0059931461807094e-03,
       -5.9989590035007109e-03, 9.9399318718064087e-04,
       9.9999750000854171e-01, -2.0029863231113675e-03,
       6.0009589966673891e-03, 1.9969863436113330e-03,
       9.9998000006833321e-01 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -5.4999999999999997e-03, 5.0000000000000002e-05,
       1.0000000000000000e-04 ]
R1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.9965683607994049e-01, -1.0131095367173987e-02,
       -2.4157213939199711e-02, 1.0106712198906203e-02,
       9.9994828599975882e-01, -1.1312359051587394e-03,
       2.4167425331870166e-02, 8.8669769700012156e-04,
       9.9970753189121397e-01 ]
R2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.9979345244022166e-01, -9.0890313858204546e-03,
       -1.8178062771640992e-02, 9.1073703409417020e-03,
       9.9995809799070157e-01, 9.2631975642785719e-04,
       1.8168881724946229e-02, -1.0916827770848069e-03,
       9.9983433626055229e-01 ]
P1: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 4.9620908166207812e+02, 0., 3.3609033584594727e+02, 0., 0.,
       4.9620908166207812e+02, 2.4042728805541992e+02, 0., 0., 0., 1.,
       0. ]
P2: !!opencv-matrix
   rows: 3
   cols: 4
   dt: d
   data: [ 4.9620908166207812e+02, 0., 3.3609033584594727e+02,
       -2.7297137648584537e+00, 0., 4.9620908166207812e+02,
       2.4042728805541992e+02, 0., 0., 0., 1., 0. ]
Q: !!opencv-matrix
   rows: 4
   cols: 4
   dt: d
   data: [ 1., 0., 0., -3.3609033584594727e+02, 0., 1., 0.,
       -2.4042728805541992e+02, 0., 0., 0., 4.9620908166207812e+02, 0.,
       0., 1.8178062771640396e+02, 0. ]
baseline_m: 5.5011362462676740e-03
