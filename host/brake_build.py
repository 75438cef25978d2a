"""Build and flash the brake board's firmware for the Arduino Uno, without an IDE.

The project's own build rules: avr-gcc / avr-g++ (Debian ``gcc-avr``, ``avr-libc``)
compile the Arduino AVR core (Debian ``arduino-core-avr``) and the sketch folder
``firmware/arduino_brake`` (the .ino and every .cpp beside it, as the IDE does) for the
ATmega328P at 16 MHz, with the IDE's own defines; our sources with ``-Wall -Wextra
-Werror``. The result is ``build/arduino_brake/arduino_brake.elf`` and ``.hex``, with
its flash and RAM use against the chip's 32 KB / 2 KB. ``flash_command`` is the
avrdude line that uploads it through the Uno's bootloader.

The core's ``WString.cpp`` is left out: avr-gcc 5.4 cannot compile it against Debian's
headers (``DECIMAL_DIG``) and the sketch uses no ``String``.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
from collections.abc import Sequence

from atomic_io import write_text_atomic

ROOT = pathlib.Path(__file__).resolve().parent.parent
SKETCH_DIR = ROOT / "firmware" / "arduino_brake"
BUILD_DIR = ROOT / "build" / "arduino_brake"
CORE_DIR = ROOT / "build" / "arduino_core"  # the core's objects, shared by every variant
ARDUINO_AVR = pathlib.Path(os.environ.get("ROBBIT_ARDUINO_AVR", "/usr/share/arduino/hardware/arduino/avr"))

MCU = "atmega328p"
F_CPU = 16000000
FLASH_BYTES = 32768  # ATmega328P; the Uno's bootloader keeps 512 of them
FLASH_BYTES_UNO = 32256  # what avrdude may write below the Optiboot bootloader
RAM_BYTES = 2048
CORE_SKIP = ("WString.cpp",)  # see the module docstring
TOOLS = ("avr-gcc", "avr-g++", "avr-objcopy", "avr-size")
DEBIAN_PACKAGES = "gcc-avr avr-libc arduino-core-avr avrdude"

COMMON = ["-mmcu=" + MCU, "-DF_CPU=%dL" % F_CPU, "-DARDUINO=10807", "-DARDUINO_AVR_UNO", "-DARDUINO_ARCH_AVR",
          "-Os", "-g", "-ffunction-sections", "-fdata-sections"]
CXX = ["-std=gnu++11", "-fno-exceptions", "-fno-threadsafe-statics", "-fpermissive"]
CXX_OURS = ["-std=gnu++11", "-fno-exceptions", "-fno-threadsafe-statics"]
C = ["-std=gnu11"]
WARN_OURS = ["-Wall", "-Wextra", "-Werror"]


class BrakeBuildError(RuntimeError):
    """The image could not be built (toolchain missing, a compile error, too big)."""


def missing_toolchain() -> str | None:
    """What is missing to build the image (a sentence), or None when all is there."""
    gone = [t for t in TOOLS if shutil.which(t) is None]
    if gone:
        return "%s not found (Debian: apt-get install %s; scripts/setup does it as root)" % (
            ", ".join(gone), DEBIAN_PACKAGES)
    if not (ARDUINO_AVR / "cores" / "arduino" / "Arduino.h").exists():
        return "the Arduino AVR core is not at %s (Debian: apt-get install arduino-core-avr, or set " \
               "ROBBIT_ARDUINO_AVR)" % ARDUINO_AVR
    return None


class BuildResult:
    """Paths of the image and its size: flash = .text + .data, RAM = .data + .bss (bytes)."""

    def __init__(self, elf: pathlib.Path, hexfile: pathlib.Path, text: int, data: int, bss: int) -> None:
        self.elf = elf
        self.hex = hexfile
        self.flash_bytes = text + data
        self.ram_bytes = data + bss
        self.text, self.data, self.bss = text, data, bss

    def report(self) -> str:
        return ("%s\n  flash %d bytes of %d (%.1f %%; %d below the Uno's bootloader)\n"
                "  RAM   %d bytes of %d (%.1f %%) static (.data + .bss), the rest is stack"
                % (self.elf, self.flash_bytes, FLASH_BYTES, 100.0 * self.flash_bytes / FLASH_BYTES, FLASH_BYTES_UNO,
                   self.ram_bytes, RAM_BYTES, 100.0 * self.ram_bytes / RAM_BYTES))


def _run(cmd, what):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BrakeBuildError("%s failed:\n%s%s" % (what, r.stdout, r.stderr))
    return r


def _into(path: pathlib.Path, head: list[str], what: str, tail: Sequence[str] = ()) -> None:
    """Run ``head + [tmp] + tail`` writing a file beside ``path``, then move it onto ``path``
    (os.replace): a reader of ``path`` (the simulated board loading the .elf, a second
    build, another test worker) sees the old file or the new one, never half of one."""
    tmp = path.with_name(".%s.%d.tmp" % (path.name, os.getpid()))
    try:
        _run(head + [str(tmp)] + list(tail), what)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _stale(obj, src, extra=()):
    if not obj.exists():
        return True
    t = obj.stat().st_mtime
    return any(p.stat().st_mtime > t for p in (src, *extra))


def build(sketch_dir: str | pathlib.Path = SKETCH_DIR, out_dir: str | pathlib.Path = BUILD_DIR,
          defines: Sequence[str] = (), core_dir: str | pathlib.Path = CORE_DIR) -> BuildResult:
    """Compile core and sketch into ``out_dir``; returns a BuildResult.

    ``defines``: extra ``NAME=VALUE`` strings for our sources (tests use them to build
    variants). Core objects are reused while they are newer than their sources.
    Raises BrakeBuildError with the compiler's message on any failure."""
    why = missing_toolchain()
    if why:
        raise BrakeBuildError(why)
    sketch_dir = pathlib.Path(sketch_dir)
    out_dir = pathlib.Path(out_dir)
    name = sketch_dir.name
    ino = sketch_dir / (name + ".ino")
    if not ino.exists():
        raise BrakeBuildError("no sketch %s (the .ino must be named after its folder, as for the IDE)" % ino)
    core_src = ARDUINO_AVR / "cores" / "arduino"
    inc = ["-I", str(core_src), "-I", str(ARDUINO_AVR / "variants" / "standard")]
    core_dir = pathlib.Path(core_dir)
    core_dir.mkdir(parents=True, exist_ok=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    objs = []
    for src in sorted(core_src.iterdir()):
        if src.name in CORE_SKIP or src.suffix not in (".c", ".cpp", ".S"):
            continue
        obj = core_dir / (src.name + ".o")
        if _stale(obj, src):
            lang = {".c": ["avr-gcc"] + C, ".cpp": ["avr-g++"] + CXX, ".S": ["avr-gcc", "-x", "assembler-with-cpp"]}
            base = lang[src.suffix][:1] + COMMON + lang[src.suffix][1:] + inc + ["-c", str(src), "-o"]
            _into(obj, base, "compiling the Arduino core's %s" % src.name)
        objs.append(obj)
    own = ["-D" + d for d in defines]
    # the IDE's preprocessing of an .ino: Arduino.h first, line numbers kept
    sketch_cpp = out_dir / (name + ".ino.cpp")
    write_text_atomic(sketch_cpp, '#include <Arduino.h>\n#line 1 "%s"\n%s' % (ino, ino.read_text()))
    sources = [sketch_cpp] + sorted(sketch_dir.glob("*.cpp"))
    for src in sources:
        obj = out_dir / (src.name + ".o")
        base = ["avr-g++"] + COMMON + CXX_OURS + WARN_OURS + own + inc + ["-I", str(sketch_dir),
                                                                        "-c", str(src), "-o"]
        _into(obj, base, "compiling %s" % src.name)
        objs.append(obj)
    elf = out_dir / (name + ".elf")
    _into(elf, ["avr-gcc", "-mmcu=" + MCU, "-Os", "-Wl,--gc-sections", "-o"], "linking %s" % elf.name,
          [str(o) for o in objs] + ["-lm"])
    hexfile = out_dir / (name + ".hex")
    _into(hexfile, ["avr-objcopy", "-O", "ihex", "-R", ".eeprom", str(elf)], "avr-objcopy")
    text, data, bss = section_sizes(elf)
    res = BuildResult(elf, hexfile, text, data, bss)
    if res.flash_bytes > FLASH_BYTES_UNO:
        raise BrakeBuildError("%s needs %d bytes of flash, the Uno has %d below its bootloader"
                              % (elf, res.flash_bytes, FLASH_BYTES_UNO))
    if res.ram_bytes > RAM_BYTES - 256:
        raise BrakeBuildError("%s needs %d bytes of static RAM: less than 256 of the %d would be left for the stack"
                              % (elf, res.ram_bytes, RAM_BYTES))
    return res


def section_sizes(elf: str | pathlib.Path) -> tuple[int, int, int]:
    """(.text, .data, .bss) bytes of an AVR ELF, from avr-size's Berkeley format."""
    r = _run(["avr-size", "--format=berkeley", str(elf)], "avr-size")
    text, data, bss = (int(x) for x in r.stdout.splitlines()[1].split()[:3])
    return text, data, bss


def flash_command(port: str, hexfile: str | pathlib.Path | None = None, baud: int = 115200,
                  programmer: str = "arduino") -> list[str]:
    """The avrdude command line (a list) that writes ``hexfile`` to an Uno on ``port``."""
    hexfile = pathlib.Path(hexfile or BUILD_DIR / "arduino_brake.hex")
    return ["avrdude", "-p", MCU, "-c", programmer, "-P", str(port), "-b", str(baud), "-D",
            "-U", "flash:w:%s:i" % hexfile]
