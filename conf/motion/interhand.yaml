# InterHand2.6M MANO annotations as the motion source: motion=interhand interhand_dir=/path/to/annotations
source: interhand
fps: 30.0
loader: {}
