"""The operator console: a server process (HTTP + websocket, JPEG) beside the loop process,
reaching the loop only through the record ring and the command slot (docs/console_protocol.md).

ring.py: tick records and every Nth frame, loop -> server (seqlock, shared memory).
slot.py: one command at a time, server -> loop, and the loop's acks back.
server.py: the aiohttp server process. app.py: the `console` command that runs both.
"""
