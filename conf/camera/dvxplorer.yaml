# iniVation DVXplorer (640x480). Intrinsics unknown: same vertical FoV as the training camera.
name: dvxplorer
width: 640
height: 480
K: null
