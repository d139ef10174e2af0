# rosdep keys of the Python libraries that rosdistro's rosdep/python.yaml does not define
# (named as its pip keys are). Let rosdep resolve them before `rosdep install`:
#   echo "yaml file://$PWD/src/tether_formation/rosdep.yaml" |
#       sudo tee /etc/ros/rosdep/sources.list.d/50-tether-formation.list && rosdep update
python3-dask-pip:
  debian:
    pip:
      packages: [dask]
  ubuntu:
    pip:
      packages: [dask]
python3-distributed-pip:
  debian:
    pip:
      packages: [distributed]
  ubuntu:
    pip:
      packages: [distributed]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
