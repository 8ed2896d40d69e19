# ros2 launch "$(reidmot ros2 --shipped-files launch)" [params_file:=FILE] [fastdds:=--fastdds-profile]
# Starts `reidmot ros2` with the shipped parameter file next to this one (or params_file).
launch:
- arg:
    name: params_file
    default: "$(dirname)/reidmot_params.yaml"
- arg:
    name: fastdds
    default: ""
- executable:
    cmd: "reidmot ros2 $(var fastdds) --ros-args --params-file $(var params_file)"
    name: reidmot_tracker
    output: screen
    sigterm_timeout: "5"
