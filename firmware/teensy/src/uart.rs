//! UART0 on Teensy pins 0 (RX) / 1 (TX), 8N1 at `inlock_wire::BAUD_RATE`: transmit from a ring by
//! the TDRE interrupt, receive into a ring by the RDRF interrupt. K20 reference manual, chapter
//! "Universal Asynchronous Receiver/Transmitter (UART)".

use crate::isr_cell::IsrCell;
use inlock_fw_logic::divisors::uart_divisor;
use inlock_fw_logic::hw::ByteSink;
use inlock_fw_logic::ring::{Consumer, Producer, Ring};
use mk20d7_pac as pac;

/// Transmit ring, bytes: ~0.25 s of the telemetry (≈ 8 kB/s), so bursts never drop frames.
pub const TX_RING: usize = 2048;
/// Receive ring, bytes (sized in the logic crate, whose tests check a SetConfig fits).
pub use inlock_fw_logic::link::RX_RING;

static TX: Ring<TX_RING> = Ring::new();
static RX: Ring<RX_RING> = Ring::new();
/// The interrupt's ends of the rings.
static ISR_ENDS: IsrCell<(Consumer<TX_RING>, Producer<RX_RING>)> = IsrCell::new();
/// Received bytes lost to a full ring or to framing/overrun errors.
static RX_LOST: core::sync::atomic::AtomicU32 = core::sync::atomic::AtomicU32::new(0);

const SCGC4_UART0: u32 = 1 << 10;
const SCGC5_PORTB: u32 = 1 << 10;
const C2_TIE: u8 = 1 << 7;
const C2_RIE: u8 = 1 << 5;
const C2_TE: u8 = 1 << 3;
const C2_RE: u8 = 1 << 2;
const S1_TDRE: u8 = 1 << 7;
const S1_TC: u8 = 1 << 6;
const S1_RDRF: u8 = 1 << 5;
const PFIFO_RXFE: u8 = 1 << 3;
const CFIFO_RXFLUSH: u8 = 1 << 6;
const S1_ERRORS: u8 = (1 << 3) | (1 << 2) | (1 << 1) | (1 << 0); // OR, NF, FE, PF
/// PCR: MUX = 3 (UART0 on PTB16/PTB17).
const PCR_MUX_ALT3: u32 = 3 << 8;
const PCR_PE: u32 = 1 << 1;
const PCR_PS: u32 = 1 << 0;
const PCR_DSE: u32 = 1 << 6;
const PCR_SRE: u32 = 1 << 2;

/// The main loop's ends: a [`ByteSink`] for the link, and the receive side.
#[derive(Debug)]
pub struct Uart {
    tx: Producer<TX_RING>,
    rx: Consumer<RX_RING>,
}

/// Sets up UART0 at `baud` for a module clock of `core_hz`; `None` if the divisor is out of range
/// or `init` ran before.
pub fn init(
    uart: pac::Uart0,
    sim: &pac::Sim,
    portb: &pac::Portb,
    core_hz: u32,
    baud: u32,
) -> Option<Uart> {
    let div = uart_divisor(core_hz, baud)?;
    let (tx, isr_tx) = TX.split()?;
    let (isr_rx, rx) = RX.split()?;
    sim.scgc4()
        .modify(|r, w| unsafe { w.bits(r.bits() | SCGC4_UART0) });
    sim.scgc5()
        .modify(|r, w| unsafe { w.bits(r.bits() | SCGC5_PORTB) });
    portb
        .pcr(16)
        .write(|w| unsafe { w.bits(PCR_MUX_ALT3 | PCR_PE | PCR_PS) }); // RX, pull-up
    portb
        .pcr(17)
        .write(|w| unsafe { w.bits(PCR_MUX_ALT3 | PCR_DSE | PCR_SRE) }); // TX
    uart.c2().write(|w| unsafe { w.bits(0) });
    // BDH must be written before BDL: the write to BDL latches the new SBR.
    uart.bdh()
        .write(|w| unsafe { w.bits(((div.sbr >> 8) & 0x1F) as u8) });
    uart.bdl().write(|w| unsafe { w.bits(div.sbr as u8) });
    uart.c4().write(|w| unsafe { w.bits(div.brfa & 0x1F) });
    uart.c1().write(|w| unsafe { w.bits(0) }); // 8 data bits, no parity
    // Receive FIFO on (8 bytes = 170 µs at 460.8 kBd), so that the sample interrupt, which
    // preempts this one (its worst case with the ADC: `cargo xtask mcu-bench --lock`), and the
    // critical sections (`cargo xtask flash --hex-only F.hex`) can never overrun the receiver;
    // transmit FIFO off (one TDRE per byte).
    // PFIFO may only change while TE and RE are off (C2 = 0 above).
    uart.pfifo().write(|w| unsafe { w.bits(PFIFO_RXFE) });
    uart.cfifo().write(|w| unsafe { w.bits(CFIFO_RXFLUSH) });
    uart.rwfifo().write(|w| unsafe { w.bits(1) }); // RDRF as soon as one byte waits
    ISR_ENDS.init((isr_tx, isr_rx)).ok()?;
    uart.c2()
        .write(|w| unsafe { w.bits(C2_TE | C2_RE | C2_RIE) });
    // SAFETY: the handler only touches the rings through ISR_ENDS, set just above.
    unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::UART0_RX_TX) };
    Some(Uart { tx, rx })
}

impl Uart {
    /// Moves received bytes into `out`; returns how many.
    pub fn read(&mut self, out: &mut [u8]) -> usize {
        self.rx.pop_into(out)
    }
}

impl ByteSink for Uart {
    fn push_all(&mut self, bytes: &[u8]) -> bool {
        let ok = self.tx.push_all(bytes);
        if ok {
            // Read-modify-write of C2 shared with the interrupt (which clears TIE): atomically.
            cortex_m::interrupt::free(|_| {
                // SAFETY: C2 is only modified inside critical sections or the UART0 handler.
                let uart = unsafe { &*pac::Uart0::ptr() };
                uart.c2()
                    .modify(|r, w| unsafe { w.bits(r.bits() | C2_TIE) });
            });
        }
        ok
    }
}

// The PAC's vector table calls this symbol (mk20d7-pac has no `#[interrupt]` macro).
#[unsafe(no_mangle)]
#[allow(non_snake_case)]
extern "C" fn UART0_RX_TX() {
    // SAFETY: this handler is the only code touching D and S1 while the UART runs.
    let uart = unsafe { &*pac::Uart0::ptr() };
    // No global critical section: it would hold off the sample tick (PIT0) for the whole handler.
    {
        // SAFETY: this handler owns ISR_ENDS (set before UART0 was unmasked).
        let Some((tx, rx)) = (unsafe { ISR_ENDS.get_mut() }) else {
            uart.c2().write(|w| unsafe { w.bits(0) });
            return;
        };
        // Drain the receive FIFO; reading S1 then D pops a byte and clears the error flags.
        // (D is only read while RCFIFO counts a byte: reading an empty FIFO underflows it.)
        let mut s1 = uart.s1().read().bits();
        while uart.rcfifo().read().bits() > 0 {
            let byte = uart.d().read().bits();
            if s1 & S1_ERRORS != 0 || !rx.push(byte) {
                RX_LOST.fetch_add(1, core::sync::atomic::Ordering::Relaxed);
            }
            s1 = uart.s1().read().bits();
        }
        if s1 & S1_ERRORS != 0 && s1 & S1_RDRF == 0 {
            // An overrun with the FIFO already drained: S1 then D clears it.
            let _ = uart.d().read().bits();
            RX_LOST.fetch_add(1, core::sync::atomic::Ordering::Relaxed);
            uart.cfifo().write(|w| unsafe { w.bits(CFIFO_RXFLUSH) });
        }
        if s1 & S1_TDRE != 0 && uart.c2().read().bits() & C2_TIE != 0 {
            match tx.pop() {
                // Reading S1 (above) then writing D clears TDRE.
                Some(b) => {
                    uart.d().write(|w| unsafe { w.bits(b) });
                }
                None => {
                    // Read-modify-write of C2 shared with `push_all` (thread mode, which does its
                    // own inside a critical section that this handler cannot interrupt).
                    uart.c2()
                        .modify(|r, w| unsafe { w.bits(r.bits() & !C2_TIE) });
                }
            }
        }
    }
}

/// Writes `bytes` by polling, interrupts off (panic and fault reports): the ring is bypassed.
pub fn write_blocking(bytes: &[u8]) {
    // SAFETY: called with interrupts disabled on the way to a reset; nothing else runs.
    let uart = unsafe { &*pac::Uart0::ptr() };
    // SAFETY: a read of SIM_SCGC4.
    let sim = unsafe { &*pac::Sim::ptr() };
    if sim.scgc4().read().bits() & SCGC4_UART0 == 0 {
        // Not clocked (the USB-link image): any UART0 access would fault.
        return;
    }
    uart.c2()
        .modify(|r, w| unsafe { w.bits((r.bits() | C2_TE) & !C2_TIE) });
    for &b in bytes {
        let mut polls = 0u32;
        while uart.s1().read().bits() & S1_TDRE == 0 && polls < 100_000 {
            polls += 1;
        }
        uart.d().write(|w| unsafe { w.bits(b) });
    }
    let mut polls = 0u32;
    while uart.s1().read().bits() & S1_TC == 0 && polls < 1_000_000 {
        polls += 1;
    }
}
