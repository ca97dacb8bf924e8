# A controller of one's own (examples/my_controller/keepaway.py): the class, its option name (the
# value of episodes.csv's controller column) and its constructor's keys.
_target_: keepaway.KeepAway
name: keepaway
# Cost added per believed x-agent within `margin` of a move's cell (in steps of path length).
caution: 3.0
# Manhattan distance that counts as near.
margin: 1
