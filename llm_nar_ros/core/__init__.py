"""ROS-free, torch-free MAPF core: grid maps, instances, the environment, observations and the CBS expert."""
