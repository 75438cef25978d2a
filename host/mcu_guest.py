"""The MicroPython code the emulated board runs once after boot (host/mcu_runtime.py).

- ``_HostFS``: a VFS over the file blob QEMU loaded into PSRAM (host/mcu_image.py
  ``FirmwareFiles``): ``stat``/``ilistdir`` from the index, ``open`` copies a file out
  of the blob into a ``BytesIO`` (the heap holds what is imported, as from a flash
  file system);
- ``_sh(op, block)``: an ARM semihosting call (``BKPT 0xAB``), ``_open_host``;
- ``_serve(hin, hout)``: the call loop: reads one request line from the host FIFO
  ``hin`` (``I name i0 i1 ...``, ``C name text`` or ``Q``), calls ``__main__.name`` and
  writes ``R<cost_us> <result>`` or ``X<json traceback>`` to ``hout``. ``cost_us`` is
  the call's time in the guest's ``ticks_us`` (from the parsed line to the formatted
  result), i.e. thousands of instructions under ``-icount shift=0``. Its buffers are
  allocated here, before any firmware, so the call loop never allocates them later.
"""

GUEST_CODE = r"""
import sys, io, gc, json, vfs, time
def _mk():
    rl = sys.stdin.readline
    w = sys.stdout.write
    tu = time.ticks_us
    td = time.ticks_diff
    class HostFS:
        def __init__(self, dirs, files, addr, size):
            import uctypes
            self.d = dirs
            self.f = files
            self.b = memoryview(uctypes.bytearray_at(addr, size))
        def mount(self, ro, mkfs):
            pass
        def umount(self):
            pass
        def chdir(self, p):
            pass
        def getcwd(self):
            return ''
        def stat(self, p):
            if p == '/' or p in self.d:
                return (0x4000, 0, 0, 0, 0, 0, 0, 0, 0, 0)
            e = self.f.get(p)
            if e is None:
                raise OSError(2)
            return (0x8000, 0, 0, 0, 0, 0, e[1], 0, 0, 0)
        def ilistdir(self, p):
            p = p.rstrip('/')
            for q in self.d:
                if q.rsplit('/', 1)[0] == p:
                    yield (q.rsplit('/', 1)[1], 0x4000, 0)
            for q in self.f:
                if q.rsplit('/', 1)[0] == p:
                    yield (q.rsplit('/', 1)[1], 0x8000, 0)
        def open(self, p, mode):
            e = self.f.get(p)
            if e is None:
                raise OSError(2)
            return io.BytesIO(self.b[e[0]:e[0] + e[1]])
    from array import array
    from uctypes import addressof
    buf = bytearray(4096)  # the call loop's request buffer, allocated before the firmware
    mv = memoryview(buf)
    rb = array('I', [0, addressof(buf), len(buf)])
    wb = array('I', [0, 0, 0])
    def _ints(m, i, n):
        # the ints of m[i:n] (ASCII, space-separated) without a str per number: a
        # request of tens of frames would otherwise take most of the free heap
        a = []
        x = 0
        neg = False
        digit = False
        while i < n:
            c = m[i]
            if 48 <= c <= 57:
                x = x * 10 + c - 48
                digit = True
            elif c == 45:
                neg = True
            elif digit:
                a.append(-x if neg else x)
                x = 0
                neg = False
                digit = False
            i += 1
        if digit:
            a.append(-x if neg else x)
        return a
    def serve(hin, hout):
        # semihosting (BKPT 0xAB): SYS_READ 6 / SYS_WRITE 5 on host FIFOs opened by the host
        g = globals()
        rb[0] = hin
        wb[0] = hout
        while True:
            n = len(buf) - _sh(6, rb)
            while n > 0 and buf[n - 1] != 10:
                rb[1] = addressof(buf) + n
                rb[2] = len(buf) - n
                n += rb[2] - _sh(6, rb)
                rb[2] = len(buf)
            rb[1] = addressof(buf)
            if n <= 0:
                return
            line = str(mv[:n], 'utf8')
            k = line[:1]
            if k == 'Q':
                return
            t0 = tu()
            try:
                if k == 'I':
                    sp = line.find(' ', 2)
                    if sp < 0:
                        r = g[line[2:].strip()]()
                    else:
                        r = g[line[2:sp]](*_ints(mv, sp + 1, n))
                else:
                    sp = line.find(' ', 2)
                    if sp < 0:
                        r = g[line[2:].strip()]('')
                    else:
                        r = g[line[2:sp]](line[sp + 1:].rstrip('\r\n'))
                t1 = tu()
                out = ('R%d %s\n' % (td(t1, t0), '' if r is None else r)).encode()
            except Exception as e:
                s = io.StringIO()
                sys.print_exception(e, s)
                out = ('X%s\n' % json.dumps(s.getvalue())).encode()
            wb[1] = addressof(out)
            wb[2] = len(out)
            _sh(5, wb)
    return HostFS, serve
_HostFS, _serve = _mk()
del _mk
import micropython
@micropython.asm_thumb
def _sh(r0, r1):
    data(2, 0xbeab)
def _open_host(name, mode):
    from array import array
    from uctypes import addressof
    b = name + b'\0'
    h = _sh(1, array('I', [addressof(b), mode, len(name)]))
    if h < 0:
        raise OSError('semihosting cannot open %s' % name)
    return h
"""
