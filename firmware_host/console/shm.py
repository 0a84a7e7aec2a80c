"""Named shared-memory blocks for the console's rings and slot (stdlib multiprocessing).

The loop process creates (and at the end unlinks) every block; the server process attaches
by name. On Python < 3.13 an attaching process also registers the block with its
resource tracker, which would unlink it (and warn of a "leak") when that process exits,
under the loop's feet: attach() does not register.
"""

from __future__ import annotations

from multiprocessing import resource_tracker, shared_memory


def create(size: int, prefix: str) -> shared_memory.SharedMemory:
    """A new zeroed block of at least `size` bytes (name: prefix + random). Not RT-safe."""
    import secrets

    name = f"{prefix}-{secrets.token_hex(6)}"
    shm = shared_memory.SharedMemory(name=name, create=True, size=max(size, 1))
    shm.buf[:] = b"\0" * len(shm.buf)  # fault every page in now, not in the first ticks
    return shm


def attach(name: str) -> shared_memory.SharedMemory:
    """An existing block, without taking over its lifetime (the creator unlinks it)."""
    try:
        return shared_memory.SharedMemory(name=name, track=False)  # Python >= 3.13
    except TypeError:
        pass
    # Python < 3.13 registers every attach with the resource tracker. Skip that one call
    # (unregistering afterwards would also drop the creator's registration when both ends
    # share a process, as in the tests).
    register = resource_tracker.register
    resource_tracker.register = _no_register
    try:
        return shared_memory.SharedMemory(name=name)
    finally:
        resource_tracker.register = register


def _no_register(name: str, rtype: str) -> None:
    return None


def release(shm: shared_memory.SharedMemory | None, unlink: bool) -> None:
    """Close (and, for the creator, unlink) a block. Idempotent, never raises."""
    if shm is None:
        return
    try:
        shm.close()
    except BufferError:  # a numpy view still alive: the mapping goes with the process
        pass
    if unlink:
        try:
            shm.unlink()
        except FileNotFoundError:
            pass
