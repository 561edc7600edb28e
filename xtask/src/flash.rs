//! `cargo xtask flash`: release build of the Teensy firmware, ELF → Intel HEX in Rust, image
//! checks (size, flash configuration field), then `teensy_loader_cli`. Also the image helpers the
//! `mcu-bench` subcommand uses for flash and RAM figures.

use crate::beacon_image::{self, BeaconArgs};
use crate::flash_config;
use crate::stack_bound;
use crate::test::Step;
use crate::util::{capture, firmware_cargo, on_path, run as sh};
use anyhow::{Context, Result, bail, ensure};
use object::read::elf::{ElfFile32, FileHeader, ProgramHeader};
use std::path::{Path, PathBuf};

/// Arguments of `cargo xtask flash`.
#[derive(Debug, clap::Args)]
pub struct FlashArgs {
    /// Write the checked hex file here and stop (no board needed).
    #[arg(long, value_name = "PATH")]
    pub hex_only: Option<PathBuf>,
    /// Which firmware: the robot's `receiver` (default) or the ceiling `beacon`.
    #[arg(long, value_enum, default_value_t = FirmwareImage::Receiver)]
    pub image: FirmwareImage,
    /// The beacon's configuration (with `--image beacon`).
    #[command(flatten)]
    pub beacon: BeaconArgs,
    /// Estimator linked into the image: `paper` (paper mode only) or `full` (cargo
    /// feature `full`: paper and full mode, starting in full mode with
    /// data/calibration/full-sim.toml; INLOCK_CONFIG / INLOCK_CALIBRATION override the embedded
    /// files, see firmware/teensy/build.rs).
    #[arg(long, value_enum, default_value_t = FirmwareMode::Paper)]
    pub mode: FirmwareMode,
    /// Link over UART0 (pins 0/1, a USB-serial adapter) instead of the Teensy's USB port (cargo
    /// feature `uart-link`).
    #[arg(long)]
    pub uart: bool,
}

/// The link the image talks over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Link {
    /// The Teensy's own USB port, CDC-ACM (the default).
    #[default]
    Usb,
    /// UART0, cargo feature `uart-link`.
    Uart,
}

/// Which of the firmware workspace's images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum FirmwareImage {
    /// The receiver on the robot (firmware/teensy).
    #[default]
    Receiver,
    /// The ceiling beacon (firmware/beacon).
    Beacon,
}

/// Which estimator the firmware image links.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum FirmwareMode {
    /// `inlock_core::paper::PaperEstimator` only (the default build).
    #[default]
    Paper,
    /// The dispatching `inlock_core::Estimator` (paper + full), cargo feature `full`.
    Full,
}

impl FirmwareMode {
    fn features(self, link: Link) -> &'static [&'static str] {
        match (self, link) {
            (FirmwareMode::Paper, Link::Usb) => &[],
            (FirmwareMode::Full, Link::Usb) => &["--features", "full"],
            (FirmwareMode::Paper, Link::Uart) => &["--features", "uart-link"],
            (FirmwareMode::Full, Link::Uart) => &["--features", "full,uart-link"],
        }
    }

    /// Flash the image of this mode may take, bytes: the paper image 96 KiB, the full image 75 %
    /// of the chip (both asserted by [`write_checked_hex_over`]).
    pub fn flash_limit(self) -> u32 {
        match self {
            FirmwareMode::Paper => PAPER_FLASH_LIMIT_BYTES,
            FirmwareMode::Full => FULL_FLASH_LIMIT_BYTES,
        }
    }

    /// File name of the image (ELF copy and hex) of this mode.
    fn image_name(self) -> &'static str {
        match self {
            FirmwareMode::Paper => "inlock-firmware",
            FirmwareMode::Full => "inlock-firmware-full",
        }
    }
}

/// The stack grows down from the top of SRAM_U (memory.x): beyond 32 KiB it would cross into
/// SRAM_L, where an access straddling 0x2000_0000 faults.
pub const STACK_LIMIT_BYTES: u32 = 32 * 1024;

/// Flash of the MK20DX256, bytes.
pub const FLASH_SIZE: u32 = 256 * 1024;
/// Limit of the paper image, bytes.
pub const PAPER_FLASH_LIMIT_BYTES: u32 = 96 * 1024;
/// Limit of the full image, bytes: 75 % of the flash.
pub const FULL_FLASH_LIMIT_BYTES: u32 = FLASH_SIZE / 4 * 3;
/// RAM of the MK20DX256: SRAM_L 0x1FFF_8000..0x2000_0000 and SRAM_U 0x2000_0000..0x2000_8000.
pub const RAM_START: u32 = 0x1FFF_8000;
/// End of RAM (exclusive).
pub const RAM_END: u32 = 0x2000_8000;
/// Kinetis flash configuration field at 0x400..0x410 ([`flash_config`] decodes it).
pub const FLASH_CONFIG_ADDR: u32 = flash_config::ADDR;
/// The field firmware/teensy/src/startup.rs links (the bytes PJRC's images carry): backdoor key
/// and FPROT all 0xFF, FSEC 0xDE (unsecured, mass erase enabled), FOPT 0xF9 (EzPort and the NMI
/// pin disabled), FEPROT = FDPROT = 0xFF. The image check decodes the field rather than
/// comparing it with this (any unsecured, mass-erasable field is flashable).
#[cfg(test)]
pub const EXPECTED_FLASH_CONFIG: [u8; 16] = [
    0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xDE, 0xF9, 0xFF, 0xFF,
];
/// Debian's package for the loader.
const LOADER_INSTALL: &str = "sudo apt-get install teensy-loader-cli";

/// The firmware workspace's target folder (owned by `util`, which hands it to every firmware
/// cargo command; re-exported here for the image paths of `mcu-bench`).
pub use crate::util::firmware_target_dir;

/// The firmware's release ELF (the last build, whichever mode).
pub fn firmware_elf() -> PathBuf {
    firmware_target_dir().join("thumbv7em-none-eabi/release/inlock-firmware")
}

/// Builds the (paper-mode) firmware in release.
pub fn build_release() -> Result<PathBuf> {
    build_mode(FirmwareMode::Paper)
}

/// Builds the firmware of `mode` in release; returns its ELF. The full-mode ELF is copied to
/// `inlock-firmware-full` beside the other, so both can be inspected after building both.
pub fn build_mode(mode: FirmwareMode) -> Result<PathBuf> {
    build_image(mode, Link::Usb)
}

/// Builds the firmware of `mode` over `link`; returns its ELF (copied beside the default one
/// unless it is the default paper/USB image).
pub fn build_image(mode: FirmwareMode, link: Link) -> Result<PathBuf> {
    sh(firmware_cargo()
        .args(["build", "--release", "-p", "inlock-firmware"])
        .args(mode.features(link)))?;
    let elf = firmware_elf();
    if mode == FirmwareMode::Paper && link == Link::Usb {
        return Ok(elf);
    }
    let suffix = if link == Link::Uart { "-uart" } else { "" };
    let copy = elf.with_file_name(format!("{}{suffix}", mode.image_name()));
    std::fs::copy(&elf, &copy)
        .with_context(|| format!("copying {} to {}", elf.display(), copy.display()))?;
    Ok(copy)
}

/// The receiver's configuration for the three-LED beacon (firmware/teensy/three-leds.toml):
/// its image samples nine channels (firmware/teensy/build.rs).
pub fn three_leds_config() -> PathBuf {
    crate::util::root().join("firmware/teensy/three-leds.toml")
}

/// The twin's calibration for the three-LED beacon.
pub fn three_leds_calibration() -> PathBuf {
    crate::util::root().join("data/calibration/three-leds-sim.toml")
}

/// Builds the paper/USB image for the three-LED beacon (the configuration and calibration
/// above, through the build script's `INLOCK_CONFIG` / `INLOCK_CALIBRATION`); returns its ELF,
/// copied to `inlock-firmware-three-leds`.
pub fn build_three_leds() -> Result<PathBuf> {
    sh(firmware_cargo()
        .args(["build", "--release", "-p", "inlock-firmware"])
        .env("INLOCK_CONFIG", three_leds_config())
        .env("INLOCK_CALIBRATION", three_leds_calibration()))?;
    let elf = firmware_elf();
    let copy = elf.with_file_name("inlock-firmware-three-leds");
    std::fs::copy(&elf, &copy)
        .with_context(|| format!("copying {} to {}", elf.display(), copy.display()))?;
    Ok(copy)
}

/// The default hex path of `mode` (firmware/target/inlock-firmware[-full].hex).
pub fn default_hex(mode: FirmwareMode) -> PathBuf {
    firmware_target_dir().join(format!("{}.hex", mode.image_name()))
}

/// One loadable piece of an image at its load (physical) address.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segment {
    /// Load address (LMA: where the bytes sit in flash, also for .data).
    pub addr: u32,
    /// The bytes.
    pub data: Vec<u8>,
}

/// An image as laid out in flash, plus the RAM it claims.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Loadable bytes by load address, sorted, non-overlapping.
    pub segments: Vec<Segment>,
    /// RAM the image occupies at run time (.data + .bss + .uninit), bytes.
    pub ram_bytes: u32,
}

impl Image {
    /// Reads the loadable segments of a 32-bit little-endian ELF (program headers, physical
    /// addresses).
    pub fn from_elf(bytes: &[u8]) -> Result<Image> {
        let elf = ElfFile32::<object::LittleEndian>::parse(bytes).context("not a 32-bit LE ELF")?;
        let endian = elf.endian();
        let mut segments = Vec::new();
        let mut ram_bytes = 0u32;
        for ph in elf.elf_header().program_headers(endian, bytes)? {
            if ph.p_type(endian) != object::elf::PT_LOAD {
                continue;
            }
            let vaddr = ph.p_vaddr(endian);
            if (RAM_START..RAM_END).contains(&vaddr) {
                ram_bytes += ph.p_memsz(endian);
            }
            let data = ph
                .data(endian, bytes)
                .map_err(|()| anyhow::anyhow!("segment at {vaddr:#x} lies outside the file"))?;
            if !data.is_empty() {
                segments.push(Segment {
                    addr: ph.p_paddr(endian),
                    data: data.to_vec(),
                });
            }
        }
        segments.sort_by_key(|s| s.addr);
        for w in segments.windows(2) {
            let end = u64::from(w[0].addr) + w[0].data.len() as u64;
            ensure!(
                end <= u64::from(w[1].addr),
                "segments overlap at {:#x}",
                w[1].addr
            );
        }
        Ok(Image {
            segments,
            ram_bytes,
        })
    }

    /// Loadable bytes (what the flash holds), bytes.
    pub fn flash_bytes(&self) -> u32 {
        self.segments.iter().map(|s| s.data.len() as u32).sum()
    }

    /// One past the highest loaded address.
    pub fn end(&self) -> u64 {
        self.segments
            .iter()
            .map(|s| u64::from(s.addr) + s.data.len() as u64)
            .max()
            .unwrap_or(0)
    }

    /// The byte at `addr`, if loaded.
    pub fn byte_at(&self, addr: u32) -> Option<u8> {
        self.segments.iter().find_map(|s| {
            let off = addr.checked_sub(s.addr)? as usize;
            s.data.get(off).copied()
        })
    }

    /// FNV-1a 32 of flash `[0, end)` as the chip holds it after loading (gaps erased, 0xFF):
    /// the `image_hash` of the firmware's self-test report (firmware/teensy/src/image.rs).
    pub fn flash_hash(&self) -> u32 {
        let end = self.end() as u32;
        let bytes: Vec<u8> = (0..end).map(|a| self.byte_at(a).unwrap_or(0xFF)).collect();
        inlock_wire::fnv1a32_update(inlock_wire::FNV1A32_INIT, &bytes)
    }

    /// The 16 bytes of the flash configuration field.
    pub fn flash_config(&self) -> Result<[u8; 16]> {
        let mut fcf = [0u8; 16];
        for (i, b) in fcf.iter_mut().enumerate() {
            let addr = FLASH_CONFIG_ADDR + i as u32;
            *b = self
                .byte_at(addr)
                .with_context(|| format!("flash configuration byte {addr:#x} is missing"))?;
        }
        Ok(fcf)
    }

    /// The checks made before anything is written: fits in flash, the flash configuration field
    /// leaves the chip unsecured, mass-erasable and unprotected ([`flash_config::check`]), and
    /// the vector table's stack pointer and reset vector point into RAM and flash.
    pub fn check(&self) -> Result<()> {
        ensure!(!self.segments.is_empty(), "the image is empty");
        ensure!(
            self.end() <= u64::from(FLASH_SIZE),
            "the image ends at {:#x}, beyond the {} KiB flash",
            self.end(),
            FLASH_SIZE / 1024
        );
        flash_config::check(&self.flash_config()?)?;
        let word = |a: u32| -> Result<u32> {
            let b: Vec<u8> = (a..a + 4)
                .map(|x| {
                    self.byte_at(x)
                        .with_context(|| format!("vector table byte {x:#x} missing"))
                })
                .collect::<Result<_>>()?;
            Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        };
        let sp = word(0)?;
        let reset = word(4)?;
        ensure!(
            (RAM_START..=RAM_END).contains(&sp),
            "initial stack pointer {sp:#010x} is not in RAM"
        );
        ensure!(
            reset & 1 == 1 && reset < FLASH_SIZE,
            "reset vector {reset:#010x} is not a Thumb address in flash"
        );
        Ok(())
    }

    /// Intel HEX: 16-byte data records, an Extended Linear Address record wherever the upper 16
    /// address bits change, End Of File.
    pub fn to_ihex(&self) -> Result<String> {
        let mut records = Vec::new();
        let mut upper: Option<u16> = None;
        for seg in &self.segments {
            let mut addr = seg.addr;
            let mut rest = &seg.data[..];
            while !rest.is_empty() {
                let hi = (addr >> 16) as u16;
                if upper != Some(hi) {
                    records.push(ihex::Record::ExtendedLinearAddress(hi));
                    upper = Some(hi);
                }
                // Never let one record cross a 64 KiB boundary.
                let room = 0x1_0000 - (addr & 0xFFFF);
                let n = rest.len().min(16).min(room as usize);
                records.push(ihex::Record::Data {
                    offset: addr as u16,
                    value: rest[..n].to_vec(),
                });
                addr += n as u32;
                rest = &rest[n..];
            }
        }
        records.push(ihex::Record::EndOfFile);
        ihex::create_object_file_representation(&records).context("Intel HEX encoding")
    }

    /// Parses Intel HEX (data, extended linear/segment address, EOF records) back to segments.
    pub fn from_ihex(text: &str) -> Result<Image> {
        let mut base = 0u32;
        let mut segments: Vec<Segment> = Vec::new();
        let mut eof = false;
        for (i, rec) in ihex::Reader::new(text).enumerate() {
            let rec = rec.with_context(|| format!("hex record {}", i + 1))?;
            ensure!(!eof, "record {} after End Of File", i + 1);
            match rec {
                ihex::Record::Data { offset, value } => {
                    let addr = base + u32::from(offset);
                    match segments.last_mut() {
                        Some(s) if s.addr + s.data.len() as u32 == addr => s.data.extend(value),
                        _ => segments.push(Segment { addr, data: value }),
                    }
                }
                ihex::Record::ExtendedLinearAddress(hi) => base = u32::from(hi) << 16,
                ihex::Record::ExtendedSegmentAddress(seg) => base = u32::from(seg) << 4,
                ihex::Record::EndOfFile => eof = true,
                ihex::Record::StartLinearAddress(_) | ihex::Record::StartSegmentAddress { .. } => {}
            }
        }
        ensure!(eof, "no End Of File record");
        segments.sort_by_key(|s| s.addr);
        Ok(Image {
            segments,
            ram_bytes: 0,
        })
    }
}

/// The firmware's interrupt handlers and their IRQ numbers (MK20DX256 vector table, from
/// mk20d7-pac's `Interrupt`): each vector must point at the handler, not at DefaultHandler.
pub const HANDLERS: [(&str, u32); 2] = [("UART0_RX_TX", 45), ("PIT0", 68)];
/// The USB image's handler (IRQ 73), checked by [`crate::usb_image`] and a root of its stack
/// bound (a UART-link image has no `USB0` of its own).
pub const USB_HANDLER: &str = "USB0";

/// Checks that the vector table entries of [`HANDLERS`] hold those functions (Thumb bit set).
pub fn check_handlers(elf_bytes: &[u8], image: &Image) -> Result<()> {
    use object::{Object, ObjectSymbol};
    let elf = ElfFile32::<object::LittleEndian>::parse(elf_bytes).context("not a 32-bit LE ELF")?;
    for (name, irq) in HANDLERS {
        let sym = elf
            .symbols()
            .find(|s| s.name() == Ok(name))
            .with_context(|| format!("no `{name}` symbol: the interrupt handler is missing"))?;
        let at = 0x40 + 4 * irq;
        let b: Vec<u8> = (at..at + 4)
            .map(|a| {
                image
                    .byte_at(a)
                    .with_context(|| format!("vector {irq} at {a:#x} missing"))
            })
            .collect::<Result<_>>()?;
        let vector = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        ensure!(
            vector == (sym.address() as u32 | 1),
            "IRQ {irq} vector is {vector:#010x}, but {name} is at {:#010x}",
            sym.address()
        );
    }
    Ok(())
}

/// Builds the image of `mode`, checks it and writes the hex to `path`; returns the checked image.
pub fn write_checked_hex(path: &Path, mode: FirmwareMode) -> Result<Image> {
    write_checked_hex_over(path, mode, Link::Usb)
}

/// [`write_checked_hex`] for an image over `link`: also the flash limit of `mode` and, for the
/// USB link, [`crate::usb_image::check`], both before anything is written.
pub fn write_checked_hex_over(path: &Path, mode: FirmwareMode, link: Link) -> Result<Image> {
    let elf = build_image(mode, link)?;
    check_built_and_write_hex(&elf, path, mode, link)
}

/// The checks of [`write_checked_hex_over`] on an image already built at `elf`.
pub fn check_built_and_write_hex(
    elf: &Path,
    path: &Path,
    mode: FirmwareMode,
    link: Link,
) -> Result<Image> {
    let elf = elf.to_path_buf();
    let bytes = std::fs::read(&elf).with_context(|| format!("reading {}", elf.display()))?;
    let image = Image::from_elf(&bytes).with_context(|| format!("reading {}", elf.display()))?;
    // Both limits are asserted: nothing is written for an image over its limit.
    ensure!(
        image.flash_bytes() <= mode.flash_limit(),
        "the {mode:?} image takes {} B of flash, more than its limit of {} B",
        image.flash_bytes(),
        mode.flash_limit()
    );
    let mut handlers: Vec<&str> = HANDLERS.iter().map(|(n, _)| *n).collect();
    let label = match link {
        Link::Usb => {
            let usb = crate::usb_image::check(&bytes, &image)
                .with_context(|| format!("USB check of {}", elf.display()))?;
            handlers.push(USB_HANDLER);
            format!(
                "{mode:?} mode, USB CDC-ACM {:04x}:{:04x}, USB stack {} B of the flash, limit {} B",
                crate::usb_image::VID,
                crate::usb_image::PID,
                usb.stack_bytes,
                mode.flash_limit()
            )
        }
        Link::Uart => format!("{mode:?} mode, UART0 link, limit {} B", mode.flash_limit()),
    };
    let (_, jitter) = crate::tick_jitter::check(&elf)
        .with_context(|| format!("tick jitter of {}", elf.display()))?;
    eprintln!("{jitter}");
    check_and_write_hex(&elf, path, &label, &handlers)
}

/// Checks the built ELF at `elf` (image checks, hex round trip, stack bound from `Reset` and the
/// interrupt `handlers`) and writes its hex to `path`; `label` names the image in the summary.
pub fn check_and_write_hex(
    elf: &Path,
    path: &Path,
    label: &str,
    handlers: &[&str],
) -> Result<Image> {
    let bytes = std::fs::read(elf).with_context(|| format!("reading {}", elf.display()))?;
    let image = Image::from_elf(&bytes).with_context(|| format!("reading {}", elf.display()))?;
    image
        .check()
        .with_context(|| format!("checking {}", elf.display()))?;
    let fcf = image.flash_config()?;
    flash_config::check_pin33_safe(&fcf).with_context(|| format!("checking {}", elf.display()))?;
    let hex = image.to_ihex()?;
    // The file must describe exactly the checked image.
    let back = Image::from_ihex(&hex)?;
    ensure!(
        back.segments == merge(&image.segments),
        "hex round trip changed the image"
    );
    // An image whose stack does not fit is not written: no flashable file is left behind.
    check_ram(&bytes, &image, handlers)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, hex).with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "wrote {} ({label} image: {} bytes of flash, {:.1}% of {} KiB; {} bytes of static RAM; \
         FSEC 0x{:02X}, FOPT 0x{:02X}; image hash {:08x})",
        path.display(),
        image.flash_bytes(),
        100.0 * f64::from(image.flash_bytes()) / f64::from(FLASH_SIZE),
        FLASH_SIZE / 1024,
        image.ram_bytes,
        fcf[12],
        fcf[13],
        image.flash_hash()
    );
    Ok(image)
}

/// RAM of the MK20DX256, bytes.
pub const RAM_SIZE: u32 = RAM_END - RAM_START;

/// The image's worst-case stack ([`stack_bound::worst_case`], from its machine code) must stay
/// within SRAM_U ([`STACK_LIMIT_BYTES`]) and, with the statics, within the RAM; the frames of the
/// interrupt `handlers` come on top of the deepest path. Returns the bound.
pub fn check_ram(elf_bytes: &[u8], image: &Image, handlers: &[&str]) -> Result<u32> {
    let (bound, report) = stack_bound::worst_case(elf_bytes, handlers)?;
    eprintln!("{report}");
    let need = image.ram_bytes + bound;
    ensure!(
        bound <= STACK_LIMIT_BYTES && need <= RAM_SIZE,
        "stack bound {bound} B (limit {STACK_LIMIT_BYTES} B) + {} B of statics = {need} B \
         (RAM {RAM_SIZE} B)",
        image.ram_bytes
    );
    eprintln!(
        "RAM: {} B statics + {bound} B stack bound = {need} of {RAM_SIZE} B",
        image.ram_bytes
    );
    Ok(bound)
}

/// Address of the symbol `name`.
fn symbol_address(elf_bytes: &[u8], name: &str) -> Option<u32> {
    use object::{Object, ObjectSymbol};
    let elf = ElfFile32::<object::LittleEndian>::parse(elf_bytes).ok()?;
    elf.symbols()
        .find(|s| s.name() == Ok(name))
        .map(|s| s.address() as u32)
}

/// Joins segments that touch (as a hex file cannot tell them apart).
fn merge(segments: &[Segment]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for s in segments {
        match out.last_mut() {
            Some(l) if l.addr + l.data.len() as u32 == s.addr => l.data.extend_from_slice(&s.data),
            _ => out.push(s.clone()),
        }
    }
    out
}

pub fn run(args: &FlashArgs) -> Result<()> {
    let link = if args.uart { Link::Uart } else { Link::Usb };
    let path = match (&args.hex_only, args.image) {
        (Some(p), _) => p.clone(),
        (None, FirmwareImage::Receiver) => {
            let p = default_hex(args.mode);
            match link {
                Link::Usb => p,
                Link::Uart => p.with_file_name(format!("{}-uart.hex", args.mode.image_name())),
            }
        }
        (None, FirmwareImage::Beacon) => beacon_image::default_hex(&args.beacon),
    };
    match args.image {
        FirmwareImage::Receiver => write_checked_hex_over(&path, args.mode, link).map(|_| ())?,
        FirmwareImage::Beacon => {
            ensure!(
                args.mode == FirmwareMode::Paper,
                "--mode selects the receiver's estimator; the beacon has none"
            );
            beacon_image::write_checked_hex(&path, &args.beacon).map(|_| ())?
        }
    }
    if args.hex_only.is_some() {
        return Ok(());
    }
    if !on_path("teensy_loader_cli") {
        bail!(
            "teensy_loader_cli is not installed; install it with `{LOADER_INSTALL}` \
             (or run `cargo xtask provision`), then run `cargo xtask flash` again. \
             The checked hex is at {}",
            path.display()
        );
    }
    if args.mode == FirmwareMode::Full {
        eprintln!(
            "full mode: the board starts in full mode; `SetConfig` with mode = \"paper\" \
             switches back"
        );
    }
    match args.image {
        FirmwareImage::Receiver => request_bootloader(),
        // Never the 134-baud request here: a receiver plugged in beside the beacon would reboot
        // and take the beacon's image.
        FirmwareImage::Beacon => eprintln!(
            "press the beacon Teensy's program button (teensy_loader_cli -w waits for it)"
        ),
    }
    sh(std::process::Command::new("teensy_loader_cli")
        .args(["--mcu=TEENSY32", "-w", "-v"])
        .arg(&path))
}

/// Asks a running Teensy serial device for its bootloader, or tells the user to press the button.
fn request_bootloader() {
    let ports = serialport::available_ports().unwrap_or_default();
    match teensy_ports(&ports).as_slice() {
        [one] => {
            // PJRC's convention: opening the port at 134 baud makes the firmware (InLock's, or
            // any Teensyduino sketch with USB serial) jump to the bootloader.
            match serialport::new(one.as_str(), REBOOT_BAUD).open() {
                Ok(port) => {
                    drop(port);
                    eprintln!(
                        "{one}: asked the running firmware for the bootloader (134 baud); \
                         no button press needed"
                    );
                }
                Err(e) => eprintln!(
                    "{one}: could not open it at 134 baud ({e}); press the Teensy's program \
                     button (see data/udev/49-inlock.rules for user access)"
                ),
            }
        }
        [] => eprintln!(
            "no Teensy serial device ({:04x}:{:04x}) is running (a first flash, a UART0 or \
             beacon image): press the Teensy's program button (teensy_loader_cli -w waits for it)",
            crate::usb_image::VID,
            crate::usb_image::PID
        ),
        many => eprintln!(
            "several Teensy serial devices ({}): press the program button of the one to flash",
            many.join(", ")
        ),
    }
}

/// The line-coding baud rate that asks a Teensy serial device for its bootloader.
pub const REBOOT_BAUD: u32 = 134;

/// The ports of Teensy serial devices (PJRC 16C0:0483) among `ports`.
pub fn teensy_ports(ports: &[serialport::SerialPortInfo]) -> Vec<String> {
    ports
        .iter()
        .filter(|p| {
            matches!(&p.port_type, serialport::SerialPortType::UsbPort(u)
                if u.vid == crate::usb_image::VID && u.pid == crate::usb_image::PID)
        })
        .map(|p| p.port_name.clone())
        .collect()
}

/// Runs `teensy_loader_cli --mcu=TEENSY32 -v FILE` without a board; returns its output text.
/// It reads the file before looking for the board and exits 1 either way, so only the text
/// tells a good file from a bad one.
fn loader_reads(path: &Path) -> Result<String> {
    let out = capture(
        std::process::Command::new("teensy_loader_cli")
            .args(["--mcu=TEENSY32", "-v"])
            .arg(path),
    )?;
    Ok(format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    ))
}

pub fn check_dir() -> PathBuf {
    firmware_target_dir().join("xtask-checks")
}

/// Where the CI steps write the checked hex of `mode`.
fn check_hex(mode: FirmwareMode) -> PathBuf {
    check_dir().join(format!("{}.hex", mode.image_name()))
}

/// The checked hex of `mode` (built if needed: cargo does nothing when the image is up to date)
/// in the checks folder, read by `teensy_loader_cli`, which must report the image's size.
fn loader_reads_checked_hex(mode: FirmwareMode) -> Result<()> {
    let path = check_hex(mode);
    let image = write_checked_hex(&path, mode)?;
    loader_accepts(&path, &image)
}

/// `teensy_loader_cli` must read the hex at `path` and report `image`'s size.
pub fn loader_accepts(path: &Path, image: &Image) -> Result<()> {
    let text = loader_reads(path)?;
    eprintln!("{}", text.trim_end());
    let expect = format!("Read \"{}\": {} bytes", path.display(), image.flash_bytes());
    ensure!(
        text.contains(&expect),
        "teensy_loader_cli did not print `{expect}`; it said: {text}"
    );
    Ok(())
}

/// Checks this subcommand contributes to `cargo xtask test`.
pub fn test_steps() -> Vec<Step> {
    vec![
        Step::new("firmware logic tests (host)", |_| {
            sh(firmware_cargo().args([
                "test",
                "--target",
                "x86_64-unknown-linux-gnu",
                "-p",
                "inlock-fw-logic",
            ]))
        }),
        Step::new("USB driver against the engine model (host)", |_| {
            sh(firmware_cargo().args([
                "test",
                "--target",
                "x86_64-unknown-linux-gnu",
                "-p",
                "inlock-usb-fs",
            ]))
        }),
        Step::new("firmware release build + image checks", |_| {
            let path = check_hex(FirmwareMode::Paper);
            let image = write_checked_hex(&path, FirmwareMode::Paper)?;
            // The handler check must notice a vector that does not point at its handler.
            let elf = std::fs::read(firmware_elf())?;
            let mut wrong = image.clone();
            let pit0 = 0x40 + 4 * 68;
            let seg = wrong
                .segments
                .iter_mut()
                .find(|s| s.addr <= pit0 && pit0 < s.addr + s.data.len() as u32)
                .context("no segment holds the vector table")?;
            seg.data[(pit0 - seg.addr) as usize] ^= 0x10;
            ensure!(
                check_handlers(&elf, &wrong).is_err(),
                "a wrong PIT0 vector passed the check"
            );
            // The USB check must notice a wrong product ID in the identity record.
            let id_at = symbol_address(&elf, crate::usb_image::IDENTITY_SYMBOL)
                .context("no USB identity record")?;
            let mut wrong = image.clone();
            let pid_at = id_at + 14;
            let seg = wrong
                .segments
                .iter_mut()
                .find(|s| s.addr <= pid_at && pid_at < s.addr + s.data.len() as u32)
                .context("no segment holds the USB identity")?;
            seg.data[(pid_at - seg.addr) as usize] ^= 0x01;
            ensure!(
                crate::usb_image::check(&elf, &wrong).is_err(),
                "a wrong USB product ID passed the check"
            );
            // The checker itself must reject a secured FSEC and an oversized image.
            let mut secured = image.clone();
            let seg = secured
                .segments
                .iter_mut()
                .find(|s| s.addr <= 0x40C && 0x40C < s.addr + s.data.len() as u32)
                .context("no segment holds FSEC")?;
            seg.data[(0x40C - seg.addr) as usize] = 0xFF;
            ensure!(
                secured.check().is_err(),
                "an image with FSEC = 0xFF passed the check"
            );
            let mut big = image.clone();
            big.segments.push(Segment {
                addr: FLASH_SIZE - 8,
                data: vec![0; 16],
            });
            ensure!(
                big.check().is_err(),
                "an image past 256 KiB passed the check"
            );
            Ok(())
        }),
        Step::new("firmware release build, UART0 link + image checks", |_| {
            let path = check_dir().join("inlock-firmware-uart.hex");
            write_checked_hex_over(&path, FirmwareMode::Paper, Link::Uart)?;
            Ok(())
        }),
        Step::new(
            "firmware release build, three-LED beacon (nine channels) + image checks",
            |_| {
                let elf = build_three_leds()?;
                let path = check_dir().join("inlock-firmware-three-leds.hex");
                check_built_and_write_hex(&elf, &path, FirmwareMode::Paper, Link::Usb)?;
                Ok(())
            },
        ),
        Step::external("teensy_loader_cli reads the hex", |_| {
            loader_reads_checked_hex(FirmwareMode::Paper)
        }),
        Step::external("teensy_loader_cli rejects a corrupted hex", |_| {
            let good = check_hex(FirmwareMode::Paper);
            let text = std::fs::read_to_string(&good)
                .with_context(|| format!("{} (run the build step first)", good.display()))?;
            // Change one data digit in the middle without fixing the record's checksum.
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            let mid = lines.len() / 2;
            let line = &mut lines[mid];
            let pos = 9; // first data digit after ":LLAAAATT"
            let c = line.as_bytes()[pos];
            let flipped = if c == b'0' { '1' } else { '0' };
            line.replace_range(pos..pos + 1, &flipped.to_string());
            let bad = check_dir().join("corrupted.hex");
            std::fs::write(&bad, lines.join("\n") + "\n")?;
            let out = loader_reads(&bad)?;
            eprintln!("{}", out.trim_end());
            ensure!(
                out.contains("error reading intel hex file"),
                "teensy_loader_cli accepted a hex with a bad checksum: {out}"
            );
            ensure!(
                Image::from_ihex(&std::fs::read_to_string(&bad)?).is_err(),
                "our reader accepted it"
            );
            Ok(())
        }),
        Step::new("firmware logic tests, feature full (host)", |_| {
            sh(firmware_cargo().args([
                "test",
                "--target",
                "x86_64-unknown-linux-gnu",
                "-p",
                "inlock-fw-logic",
                "--features",
                "full",
            ]))
        }),
        Step::new("clippy (firmware, feature full)", |_| {
            sh(firmware_cargo().args([
                "clippy",
                "-p",
                "inlock-fw-logic",
                "-p",
                "inlock-firmware",
                "--features",
                "inlock-fw-logic/full,inlock-firmware/full",
                "--",
                "-D",
                "warnings",
            ]))
        }),
        Step::new(
            "firmware release build, feature full + image checks",
            |_| {
                let path = check_hex(FirmwareMode::Full);
                let image = write_checked_hex(&path, FirmwareMode::Full)?;
                let elf = std::fs::read(firmware_elf().with_file_name("inlock-firmware-full"))?;
                check_handlers(&elf, &image)?;
                Ok(())
            },
        ),
        Step::external("teensy_loader_cli reads the full-mode hex", |_| {
            loader_reads_checked_hex(FirmwareMode::Full)
        }),
    ]
    .into_iter()
    .chain(beacon_image::test_steps())
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image_with(fcf: [u8; 16]) -> Image {
        let mut data = vec![0u8; 0x410];
        data[0..4].copy_from_slice(&0x2000_8000u32.to_le_bytes());
        data[4..8].copy_from_slice(&0x411u32.to_le_bytes());
        data[0x400..0x410].copy_from_slice(&fcf);
        Image {
            segments: vec![Segment { addr: 0, data }],
            ram_bytes: 0,
        }
    }

    #[test]
    fn only_teensy_serial_ports_are_rebooted() {
        use serialport::{SerialPortInfo, SerialPortType, UsbPortInfo};
        let usb = |name: &str, vid, pid| SerialPortInfo {
            port_name: name.into(),
            port_type: SerialPortType::UsbPort(UsbPortInfo {
                vid,
                pid,
                serial_number: None,
                manufacturer: None,
                product: None,
            }),
        };
        let ports = [
            usb("/dev/ttyUSB0", 0x0403, 0x6001),
            usb("/dev/ttyACM0", 0x16C0, 0x0483),
            SerialPortInfo {
                port_name: "/dev/ttyS0".into(),
                port_type: SerialPortType::PciPort,
            },
            usb("/dev/ttyACM1", 0x16C0, 0x0478), // HalfKay bootloader: not a serial device
        ];
        assert_eq!(teensy_ports(&ports), vec!["/dev/ttyACM0".to_string()]);
    }

    #[test]
    fn flash_configuration_is_checked() {
        assert!(image_with(EXPECTED_FLASH_CONFIG).check().is_ok());
        let mut secured = EXPECTED_FLASH_CONFIG;
        secured[12] = 0xFF;
        let err = image_with(secured).check().unwrap_err().to_string();
        assert!(err.contains("FSEC"), "{err}");
    }

    #[test]
    fn flash_hash_covers_gaps_as_erased_flash() {
        let img = Image {
            segments: vec![
                Segment {
                    addr: 0,
                    data: vec![1, 2],
                },
                Segment {
                    addr: 4,
                    data: vec![5],
                },
            ],
            ram_bytes: 0,
        };
        let want = inlock_wire::config_hash(&[1, 2, 0xFF, 0xFF, 5]);
        assert_eq!(img.flash_hash(), want);
    }

    #[test]
    fn pjrc_and_other_unsecured_fields_pass_the_image_check() {
        // PJRC's bytes (FSEC 0xDE, FOPT 0xF9) and the former 0xFE / 0xFF field: both unsecured
        // and mass-erasable, so both are flashable.
        let mut pjrc = [0xFF; 16];
        pjrc[12] = 0xDE;
        pjrc[13] = 0xF9;
        assert_eq!(pjrc, EXPECTED_FLASH_CONFIG);
        image_with(pjrc).check().unwrap();
        let mut former = [0xFF; 16];
        former[12] = 0xFE;
        image_with(former).check().unwrap();
        assert!(flash_config::check_pin33_safe(&former).is_err());
    }

    #[test]
    fn oversized_image_is_refused() {
        let mut img = image_with(EXPECTED_FLASH_CONFIG);
        img.segments.push(Segment {
            addr: FLASH_SIZE,
            data: vec![1],
        });
        assert!(img.check().unwrap_err().to_string().contains("256 KiB"));
    }

    #[test]
    fn hex_round_trips_across_64k_with_extended_linear_address() {
        let seg_a = Segment {
            addr: 0xFFF8,
            data: (0..40u8).collect(),
        }; // crosses 0x10000
        let seg_b = Segment {
            addr: 0x2_0010,
            data: vec![0xAB; 5],
        };
        let img = Image {
            segments: vec![seg_a.clone(), seg_b.clone()],
            ram_bytes: 0,
        };
        let hex = img.to_ihex().unwrap();
        assert!(
            hex.contains(":020000040001F9"),
            "ELA record for 0x0001xxxx:\n{hex}"
        );
        assert!(hex.trim_end().ends_with(":00000001FF"));
        let back = Image::from_ihex(&hex).unwrap();
        assert_eq!(back.segments, vec![seg_a, seg_b]);
    }

    #[test]
    fn hex_without_eof_or_with_bad_checksum_is_refused() {
        let img = Image {
            segments: vec![Segment {
                addr: 0,
                data: vec![1, 2, 3],
            }],
            ram_bytes: 0,
        };
        let hex = img.to_ihex().unwrap();
        let no_eof: String = hex
            .lines()
            .filter(|l| !l.starts_with(":00000001"))
            .collect::<Vec<_>>()
            .join("\n");
        assert!(Image::from_ihex(&no_eof).is_err());
        let bad = hex.replacen(":03000000010203", ":03000000010204", 1);
        assert!(Image::from_ihex(&bad).is_err());
    }
}
