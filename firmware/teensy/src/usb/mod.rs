//! The link over the Teensy's own USB port: a CDC-ACM serial device (`/dev/ttyACM*` on Linux)
//! named as PJRC's Teensy serial devices are (VID 0x16C0, PID 0x0483, PJRC's factory serial
//! number), run by `inlock_usb_fs` on the USB0 module and serviced entirely from the USB0
//! interrupt. The application sees the same [`ByteSink`] and `read` as over UART0.
//!
//! The host opening the port at 134 baud asks for PJRC's bootloader: [`reboot_due`] then tells
//! the main loop to execute `bkpt` (caught by the Teensy 3.x's bootloader chip), after the 15 ms
//! Teensyduino waits too so that the control transfer's status stage reaches the host first.

mod chip;
mod serial_number;

use crate::isr_cell::IsrCell;
use core::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use inlock_fw_logic::hw::ByteSink;
use inlock_fw_logic::ring::{Consumer, Producer, Ring};
use inlock_usb_fs::bus::UsbFsBus;
use inlock_usb_fs::identity::SerialNumber;
use inlock_usb_fs::link::{CdcLink, RxSink, TxSource};
use mk20d7_pac as pac;
use usb_device::bus::UsbBusAllocator;

/// Transmit ring, bytes: as UART0's (~0.25 s of telemetry), so a host that pauses reading for a
/// moment loses no frame.
pub const TX_RING: usize = 2048;
/// Receive ring, bytes (sized in the logic crate, whose tests check a SetConfig fits).
pub use inlock_fw_logic::link::RX_RING;

/// Delay between the 134-baud request and `bkpt`, µs.
const REBOOT_DELAY_US: u64 = 15_000;

type Bus = UsbFsBus<chip::ChipUsb>;

static TX: Ring<TX_RING> = Ring::new();
static RX: Ring<RX_RING> = Ring::new();
/// The USB0 interrupt's state.
static ISR: IsrCell<IsrState> = IsrCell::new();
/// Received bytes lost to a full receive ring.
pub static RX_LOST: AtomicU32 = AtomicU32::new(0);
static REBOOT_REQUESTED: AtomicBool = AtomicBool::new(false);

struct TxEnd(Consumer<TX_RING>);
impl TxSource for TxEnd {
    fn peek(&mut self, out: &mut [u8]) -> usize {
        self.0.peek_into(out)
    }
    fn consume(&mut self, n: usize) {
        self.0.consume(n);
    }
}

struct RxEnd(Producer<RX_RING>);
impl RxSink for RxEnd {
    fn push(&mut self, bytes: &[u8]) -> usize {
        bytes.iter().take_while(|&&b| self.0.push(b)).count()
    }
}

struct IsrState {
    link: CdcLink<'static, Bus>,
    tx: TxEnd,
    rx: RxEnd,
}

/// The main loop's ends: a [`ByteSink`] for the link, and the receive side.
#[derive(Debug)]
pub struct Usb {
    tx: Producer<TX_RING>,
    rx: Consumer<RX_RING>,
}

/// Reads the serial number, builds the USB device (the D+ pull-up goes on: the host starts
/// enumerating) and unmasks USB0. `None` if called twice. Not inlined: the device is built on
/// the stack before it moves to its static, in this call's frame rather than in `main`'s.
#[inline(never)]
pub fn init(usb0: pac::Usb0, ftfl: &pac::Ftfl) -> Option<Usb> {
    let serial: &'static mut SerialNumber =
        cortex_m::singleton!(: SerialNumber = serial_number::read(ftfl))?;
    let alloc: &'static mut UsbBusAllocator<Bus> = cortex_m::singleton!(
        : UsbBusAllocator<Bus> = UsbBusAllocator::new(UsbFsBus::new(chip::ChipUsb::new(usb0)))
    )?;
    let (tx, isr_tx) = TX.split()?;
    let (isr_rx, rx) = RX.split()?;
    let link = CdcLink::new(alloc, serial.as_str());
    ISR.init(IsrState {
        link,
        tx: TxEnd(isr_tx),
        rx: RxEnd(isr_rx),
    })
    .ok()?;
    // SAFETY: the handler only uses ISR, initialised above.
    unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::USB0) };
    Some(Usb { tx, rx })
}

impl Usb {
    /// Moves received bytes into `out`; returns how many.
    pub fn read(&mut self, out: &mut [u8]) -> usize {
        self.rx.pop_into(out)
    }
}

impl ByteSink for Usb {
    fn push_all(&mut self, bytes: &[u8]) -> bool {
        let ok = self.tx.push_all(bytes);
        if ok {
            // The interrupt moves the bytes to the bus (it also runs on every bus event).
            cortex_m::peripheral::NVIC::pend(pac::Interrupt::USB0);
        }
        ok
    }
}

/// True once the host asked for the bootloader and [`REBOOT_DELAY_US`] have passed since
/// `first_seen_us` was recorded (the caller keeps it: `None` until the request shows).
pub fn reboot_due(now_us: u64, first_seen_us: &mut Option<u64>) -> bool {
    if !REBOOT_REQUESTED.load(Ordering::Relaxed) {
        return false;
    }
    let t0 = *first_seen_us.get_or_insert(now_us);
    now_us.saturating_sub(t0) >= REBOOT_DELAY_US
}

/// Hands the chip to PJRC's bootloader: `bkpt` halts the core, which the Teensy's bootloader
/// chip (MKL02) sees over SWD and answers by taking over (without it, the core locks up and the
/// watchdog resets it).
pub fn enter_bootloader() -> ! {
    cortex_m::interrupt::disable();
    loop {
        cortex_m::asm::bkpt();
    }
}

// The PAC's vector table calls this symbol (mk20d7-pac has no `#[interrupt]` macro).
#[unsafe(no_mangle)]
#[allow(non_snake_case)]
extern "C" fn USB0() {
    // SAFETY: this handler owns ISR (set before USB0 was unmasked).
    let Some(s) = (unsafe { ISR.get_mut() }) else {
        return;
    };
    let r = s.link.service(&mut s.tx, &mut s.rx);
    if r.rx_lost > 0 {
        RX_LOST.fetch_add(r.rx_lost as u32, Ordering::Relaxed);
    }
    if r.reboot_requested {
        REBOOT_REQUESTED.store(true, Ordering::Relaxed);
    }
}
