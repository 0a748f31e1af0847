"""The lifecycle every emulator shares: a daemon thread running `_run` until `close()`."""
import threading


class EmulatedDevice:
    """`start()` (or `with`) runs `_run` in a daemon thread; `close()` stops and joins it, releases
    the device's own resources (`_release`) and re-raises an error the thread stored in `error`.
    `_run` loops until `self._stop` is set."""

    device_name = "emulated device"

    def __init__(self):
        self.error = None  # type: Optional[BaseException]
        self._stop = threading.Event()
        self._thread = None  # type: Optional[threading.Thread]

    def _run(self) -> None:
        raise NotImplementedError

    def _release(self) -> None:
        """Close what the device holds (its link, its socket) once the thread has ended."""

    def start(self):
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=self.device_name, daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
        self._release()
        if self.error is not None:
            raise RuntimeError(f"{self.device_name} failed") from self.error

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
