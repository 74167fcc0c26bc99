"""The Arduino Mega 2560 build (`make -C firmware avr`): fits its budgets, links no heap and no
Arduino HardwareSerial, runs its boot code in .init3 before the C runtime, and platformio.ini
builds the same sources. (The 1 Mbaud build option is run in test_simavr_baud.py.)"""

from __future__ import annotations

import configparser
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import BUILD, ROOT, need_tool

pytestmark = pytest.mark.avr

ELF = BUILD / "avr" / "pentabot.elf"


def make(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["make", "-C", str(ROOT / "firmware"), f"BUILD={BUILD}", *args], capture_output=True, text=True
    )


def symbols(elf: Path) -> dict[str, int]:
    out = subprocess.run([need_tool("avr-nm"), str(elf)], capture_output=True, text=True, check=True).stdout
    table = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            table[parts[2]] = int(parts[0], 16)
    return table


@pytest.fixture(scope="module")
def avr_build(build_target):
    build_target("avr")
    proc = make("avr")  # incremental: prints the size report again
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def test_build_reports_flash_and_ram_within_budget(avr_build):
    flash = re.search(r"avr flash: (\d+) bytes", avr_build)
    ram = re.search(r"avr ram: +(\d+) bytes", avr_build)
    assert flash and ram, avr_build
    assert 1000 < int(flash.group(1)) <= 253952
    assert 100 < int(ram.group(1)) <= 6144
    assert (BUILD / "avr" / "pentabot.hex").stat().st_size > 0


def test_build_fails_when_over_budget(avr_build):
    proc = make("avr", "AVR_FLASH_BUDGET=1000")
    assert proc.returncode != 0
    assert "flash over budget" in proc.stdout


def test_no_heap_no_string_no_delay_and_no_hardware_serial(avr_build):
    syms = symbols(ELF)
    for banned in ("malloc", "free", "realloc", "_Znwj", "_Znaj", "Serial", "delay", "delayMicroseconds"):
        assert banned not in syms, f"{banned} is linked into the firmware"
    assert not [s for s in syms if s.startswith("_ZN6String")], "Arduino String is linked into the firmware"
    # The firmware's own UART0 receive and data-register-empty interrupts.
    assert "__vector_25" in syms and "__vector_26" in syms


def test_boot_code_runs_before_the_c_runtime(avr_build):
    """Coils off and the watchdog stopped in .init3, before .data/.bss init (.init4) and main."""
    syms = symbols(ELF)
    boot = syms["pentabot_boot_init3"]
    # (no __do_copy_data when the image has no initialized data: the pin table is code now)
    assert boot < syms.get("__do_copy_data", boot + 1) and boot < syms["__do_clear_bss"] and boot < syms["main"]
    dis = subprocess.run([need_tool("avr-objdump"), "-d", str(ELF)], capture_output=True, text=True, check=True).stdout
    body = dis.split("<pentabot_boot_init3>:", 1)[1].split("\n\n", 1)[0]
    assert "out\t0x34, r1" in body  # MCUSR = 0 (clears WDRF, else the watchdog cannot be stopped)
    assert "sts\t0x0060" in body  # WDTCSR: watchdog disabled
    # The PWM pins' DDR/PORT writes come first: DDRE (0x0d) is set before MCUSR is touched.
    assert body.index("out\t0x0d") < body.index("out\t0x34, r1")
    assert "ret" not in body.split("\n")[-1]  # naked: falls through into .init4


def test_platformio_ini_builds_the_same_sources():
    ini = configparser.ConfigParser()
    ini.read(ROOT / "platformio.ini")
    mega = ini["env:megaatmega2560"]
    assert (mega["platform"], mega["board"], mega["framework"]) == ("atmelavr", "megaatmega2560", "arduino")
    assert mega["upload_protocol"] == "wiring" and mega["upload_speed"] == "115200"
    assert ini["env:native"]["platform"] == "native"
    src_dir = ROOT / ini["platformio"]["src_dir"]

    def selected(env: str) -> set[Path]:
        files: set[Path] = set()
        for sign, pattern in re.findall(r"([+-])<([^>]+)>", ini[env]["build_src_filter"]):
            hits = set(src_dir.glob(pattern))
            files = files | hits if sign == "+" else files - hits
        return files

    make_sources = set((ROOT / "firmware" / "core").glob("*.cpp")) | set((ROOT / "firmware" / "board").glob("*.cpp"))
    assert selected("env:megaatmega2560") == make_sources
    native = selected("env:native")
    assert native == set((ROOT / "firmware" / "core").glob("*.cpp"))
    # `pio test -e native`: one test application in test_dir/test_*/, run by the custom runner
    test_dir = ROOT / ini["platformio"]["test_dir"]
    assert (test_dir / "test_core" / "test_core.cpp").is_file()
    assert not list(test_dir.glob("*.cpp")), "C++ files in the root of test_dir are built into every test"
    assert ini["env:native"]["test_framework"] == "custom" and ini["env:native"]["test_build_src"] == "yes"
    assert "class CustomTestRunner" in (test_dir / "test_custom_runner.py").read_text()
    assert ini["env:megaatmega2560"]["test_ignore"] == "*"
    # every environment gets the build id, from the script the dynamic build flag runs
    assert ini["env"]["build_flags"] == "!python firmware/pio_build_id.py"
    build_id = subprocess.run([sys.executable, str(ROOT / "firmware" / "pio_build_id.py")], capture_output=True,
                              text=True, check=True).stdout.strip()
    assert re.fullmatch(r"-DPENTABOT_BUILD_ID=0x[0-9a-f]+UL", build_id), build_id
    for env in ("env:megaatmega2560", "env:megaatmega2560_1mbaud", "env:native"):
        assert ini[env]["build_flags"].split()[0] == "${env.build_flags}", env
        for inc in re.findall(r"-I\s*(\S+)", ini[env]["build_flags"]):
            assert (ROOT / inc).is_dir(), f"{env}: include dir {inc} missing"
    script = ini["env:native"]["extra_scripts"].split(":", 1)[1]
    assert (ROOT / script).is_file()
