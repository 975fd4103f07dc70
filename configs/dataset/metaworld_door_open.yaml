# MetaWorld door-open-v3 expert demos, the video-free copy of the README's recipe:
#   tamma-exp record-metaworld task=door-open-v3 root=data/door_open   (or tamma-record-metaworld)
#   lerobot-edit-dataset ... --new_repo_id=local/door_open_pc --new_root=data/door_open_pc (remove the video)
# Keys are LeRobot's DatasetConfig fields.
repo_id: local/door_open_pc
root: data/door_open_pc
