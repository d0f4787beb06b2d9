# DAVIS346 as in Ev2Hands-S (346x260, vertical FoV 30 deg: f = 130/tan 15 deg ~ 485.17 px, c = (173, 130)).
name: davis346
width: 346
height: 260
fx: 485.1701
fy: 485.1701
cx: 173.0
cy: 130.0
K: null
