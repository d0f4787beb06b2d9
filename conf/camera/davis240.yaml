# DAVIS240 (240x180). Intrinsics unknown here: same vertical FoV as the training camera (f = 335.89 px).
# Give the calibrated ones with camera.K=[[fx,0,cx],[0,fy,cy],[0,0,1]] or camera.fx=... camera.fy=... .
name: davis240
width: 240
height: 180
K: null
