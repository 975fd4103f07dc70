# ARX5 desk "drawer" demos with point clouds made from the recorded depth:
#   tamma-exp record   (sim follower + scripted leader -> data/desk_drawer)
#   tamma-add-pointclouds --root data/desk_drawer --repo-id local/desk_drawer --new-root data/desk_drawer_pc
repo_id: local/desk_drawer_pc
root: data/desk_drawer_pc
