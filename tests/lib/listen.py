"""Binds 127.0.0.1 on a free port, writes the port to PORTFILE, then becomes the server (exec)
with the listening socket as its descriptor 3 (`--listen-fd 3`): the caller learns the address
from the file it named, never from the server's output, and the pid it started is the
server's own, for signals. Used by tests/lib/serve.sh and the dashboard's browser harnesses.

    python3 tests/lib/listen.py PORTFILE photoservo serve ARGS...
"""
import os
import socket
import sys

s = socket.socket()
s.bind(("127.0.0.1", 0))
s.listen(1024)
if s.fileno() != 3:
    os.dup2(s.fileno(), 3)
os.set_inheritable(3, True)  # dup2 onto itself would leave close-on-exec set
with open(sys.argv[1] + ".tmp", "w") as f:
    f.write(str(s.getsockname()[1]))
os.rename(sys.argv[1] + ".tmp", sys.argv[1])
os.execvp(sys.argv[2], sys.argv[2:] + ["--listen-fd", "3"])
