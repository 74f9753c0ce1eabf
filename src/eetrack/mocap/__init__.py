"""Motion capture files: BVH reading and mocap reduced to the 15 joints of eetrack."""
