//! Provisioning of the vcan microVM: host packages, the guest kernel and its
//! modules, and the initramfs.
//!
//! Invariants:
//! - Host packages come from apt and are installed only when missing
//!   (qemu-system-x86, busybox-static, can-utils).
//! - The guest kernel is Debian's `linux-image-amd64` dependency, fetched with
//!   `apt-get download` and unpacked with `dpkg-deb -x` under `target/vm/`;
//!   it is never installed on the host. `target/vm/kernel/` is complete when its
//!   `READY` file exists (written last, after an atomic rename), so an
//!   interrupted run re-provisions instead of booting half a kernel.
//! - Modules are stored uncompressed (busybox insmod cannot read .ko.xz) in
//!   dependency order computed from each module's own `.modinfo` `depends=`.
//! - `target/vm/kernel/wanted` records the module list it was built for; a
//!   cached kernel directory built for another list (an older harness) is
//!   rebuilt from the cached .deb, never booted without a module it needs.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};

use super::cpio::CpioWriter;

/// Apt packages the harness needs on the host, with a command that proves each is present.
const HOST_PACKAGES: &[(&str, HostCheck)] = &[
    ("qemu-system-x86", HostCheck::Command("qemu-system-x86_64")),
    ("busybox-static", HostCheck::Package),
    ("can-utils", HostCheck::Command("candump")),
];

/// Modules the guest needs; their dependencies are added from `modules.dep`.
/// Order matters only as a tie-break: dependencies always load first.
/// `sja1000` + `kvaser_pci` drive the two emulated Kvaser PCIcan boards
/// (SJA1000 controllers on one QEMU `can-bus`) that give the guest can0/can1.
const WANTED_MODULES: &[&str] = &[
    "can",
    "can_raw",
    "can_dev",
    "sja1000",
    "kvaser_pci",
    "vcan",
    "virtio_pci",
    "9pnet_virtio",
    "9p",
];

/// Statically linked busybox from `busybox-static` (the dynamic `busybox`
/// package uses the same path, hence the package check).
const BUSYBOX: &str = "/bin/busybox";

enum HostCheck {
    /// Present when this command is on PATH.
    Command(&'static str),
    /// Present when dpkg says the package is installed.
    Package,
}

/// Everything needed to boot the guest.
#[derive(Debug, Clone)]
pub struct VmImage {
    /// The guest kernel (bzImage).
    pub kernel: PathBuf,
    /// Uncompressed modules in load order.
    pub modules: Vec<PathBuf>,
    /// Kernel package the files came from, e.g. `linux-image-6.1.0-58-amd64`.
    pub kernel_package: String,
}

/// Installs missing host packages and makes sure `vm_dir/kernel` holds a
/// guest kernel and modules; cheap when already provisioned.
pub fn provision(vm_dir: &Path) -> Result<VmImage> {
    fs::create_dir_all(vm_dir).with_context(|| format!("creating {}", vm_dir.display()))?;
    let mut apt = Apt::new(vm_dir);
    ensure_host_packages(&mut apt)?;
    ensure_kernel(&mut apt, vm_dir)
}

/// Wraps apt-get so that `apt-get update` runs at most once, and only when a
/// look-up or install fails (a fresh machine may have no package lists).
struct Apt {
    log: PathBuf,
    updated: bool,
}

impl Apt {
    fn new(vm_dir: &Path) -> Self {
        Self {
            log: vm_dir.join("apt.log"),
            updated: false,
        }
    }

    fn update(&mut self) -> Result<()> {
        if !self.updated {
            self.updated = true;
            println!("vm: apt-get update");
            self.run(Command::new("apt-get").arg("update"))?;
        }
        Ok(())
    }

    fn install(&mut self, pkgs: &[&str]) -> Result<()> {
        let attempt = |apt: &Self| {
            apt.run(
                Command::new("apt-get")
                    .args(["install", "-y", "--no-install-recommends"])
                    .args(pkgs),
            )
        };
        match attempt(self) {
            Err(_) if !self.updated => {
                self.update()?;
                attempt(self)
            }
            r => r,
        }
    }

    /// The versioned kernel image package `linux-image-amd64` depends on.
    fn kernel_package(&mut self) -> Result<String> {
        for _ in 0..2 {
            let out = Command::new("apt-cache")
                .args(["depends", "linux-image-amd64"])
                .output()
                .context("running apt-cache")?;
            let text = String::from_utf8_lossy(&out.stdout);
            if let Some(p) = parse_kernel_dependency(&text) {
                return Ok(p);
            }
            if self.updated {
                break;
            }
            self.update()?;
        }
        bail!("apt-cache depends linux-image-amd64 names no linux-image-<version>-amd64 package")
    }

    fn download(&mut self, pkg: &str, dir: &Path) -> Result<PathBuf> {
        let attempt = |apt: &Self| {
            apt.run(
                Command::new("apt-get")
                    .args(["download", pkg])
                    .current_dir(dir),
            )
        };
        match attempt(self) {
            Err(_) if !self.updated => {
                self.update()?;
                attempt(self)?;
            }
            r => r?,
        }
        find_deb(dir, pkg)?.with_context(|| {
            format!(
                "apt-get download {pkg} left no {pkg}_*.deb in {}",
                dir.display()
            )
        })
    }

    /// Runs an apt command as root, appending its output to the apt log.
    fn run(&self, cmd: &mut Command) -> Result<()> {
        let log = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .with_context(|| format!("opening {}", self.log.display()))?;
        let err = log.try_clone()?;
        let status = cmd
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(err)
            .status()
            .with_context(|| format!("running {cmd:?}"))?;
        ensure!(
            status.success(),
            "{cmd:?} failed ({status}); see {}:\n{}",
            self.log.display(),
            tail(&self.log, 15)
        );
        Ok(())
    }
}

fn ensure_host_packages(apt: &mut Apt) -> Result<()> {
    let missing: Vec<&str> = HOST_PACKAGES
        .iter()
        .filter(|(pkg, check)| match check {
            HostCheck::Command(c) => !command_exists(c),
            HostCheck::Package => !package_installed(pkg),
        })
        .map(|(pkg, _)| *pkg)
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    ensure!(
        is_root(),
        "the vcan harness needs these apt packages: {}; run as root or install them",
        missing.join(" ")
    );
    let t = Instant::now();
    println!("vm: apt-get install {}", missing.join(" "));
    apt.install(&missing)?;
    println!("vm: installed in {:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}

fn ensure_kernel(apt: &mut Apt, vm_dir: &Path) -> Result<VmImage> {
    let kdir = vm_dir.join("kernel");
    if let Some(img) = load_kernel_dir(&kdir)? {
        return Ok(img);
    }
    let t = Instant::now();
    let pkg = apt.kernel_package()?;
    let debs = vm_dir.join("debs");
    fs::create_dir_all(&debs)?;
    let deb = match find_deb(&debs, &pkg)? {
        Some(d) => d,
        None => {
            println!("vm: apt-get download {pkg}");
            apt.download(&pkg, &debs)?
        }
    };

    let unpacked = vm_dir.join("kernel.unpack");
    let staged = vm_dir.join("kernel.new");
    for d in [&unpacked, &staged] {
        remove_dir_if_exists(d)?;
    }
    println!("vm: dpkg-deb -x {}", deb.display());
    run_checked(Command::new("dpkg-deb").arg("-x").arg(&deb).arg(&unpacked))?;

    let moddir = find_module_dir(&unpacked)?;
    let release = moddir
        .file_name()
        .and_then(|s| s.to_str())
        .context("module directory name")?
        .to_owned();
    let vmlinuz = ["boot", "usr/boot"]
        .iter()
        .map(|b| unpacked.join(b).join(format!("vmlinuz-{release}")))
        .find(|p| p.is_file())
        .with_context(|| format!("no vmlinuz-{release} in {}", deb.display()))?;

    let builtin: BTreeSet<String> = fs::read_to_string(moddir.join("modules.builtin"))
        .unwrap_or_default()
        .lines()
        .map(module_name)
        .collect();
    let index = index_modules(&moddir.join("kernel"))?;
    let order = load_order(WANTED_MODULES, &builtin, |name| {
        index.get(name).map(|p| read_module(p)).transpose()
    })?;

    fs::create_dir_all(staged.join("modules"))?;
    fs::copy(&vmlinuz, staged.join("vmlinuz"))?;
    let mut names = Vec::new();
    for (i, m) in order.iter().enumerate() {
        let name = format!("{i:02}-{}.ko", m.name);
        fs::write(staged.join("modules").join(&name), &m.data)?;
        names.push(name);
    }
    fs::write(staged.join("modules/order"), names.join("\n") + "\n")?;
    fs::write(staged.join("wanted"), wanted_list())?;
    remove_dir_if_exists(&kdir)?;
    fs::rename(&staged, &kdir)?;
    fs::write(kdir.join("READY"), format!("{pkg}\n"))?;
    remove_dir_if_exists(&unpacked)?;
    println!(
        "vm: guest kernel {release} with {} modules ready in {:.1} s",
        names.len(),
        t.elapsed().as_secs_f64()
    );
    load_kernel_dir(&kdir)?.context("kernel directory incomplete right after provisioning")
}

/// Reads a provisioned kernel directory; `None` if it is missing or incomplete.
fn load_kernel_dir(kdir: &Path) -> Result<Option<VmImage>> {
    let Ok(pkg) = fs::read_to_string(kdir.join("READY")) else {
        return Ok(None);
    };
    if fs::read_to_string(kdir.join("wanted")).ok().as_deref() != Some(wanted_list().as_str()) {
        return Ok(None);
    }
    let kernel = kdir.join("vmlinuz");
    let Ok(order) = fs::read_to_string(kdir.join("modules/order")) else {
        return Ok(None);
    };
    let modules: Vec<PathBuf> = order
        .lines()
        .filter(|l| !l.is_empty())
        .map(|l| kdir.join("modules").join(l))
        .collect();
    if !kernel.is_file() || modules.is_empty() || modules.iter().any(|m| !m.is_file()) {
        return Ok(None);
    }
    Ok(Some(VmImage {
        kernel,
        modules,
        kernel_package: pkg.trim().to_owned(),
    }))
}

/// The content of `kernel/wanted`: [`WANTED_MODULES`], one a line.
fn wanted_list() -> String {
    WANTED_MODULES.iter().map(|m| format!("{m}\n")).collect()
}

/// Writes the gzip-compressed newc initramfs: busybox, `/init`, the modules
/// and their load order.
pub fn build_initramfs(img: &VmImage, init_script: &Path, out: &Path) -> Result<()> {
    let mut w = CpioWriter::new(Vec::new());
    for d in ["bin", "dev", "proc", "sys", "host", "tmp", "modules"] {
        w.dir(d, 0o755)?;
    }
    w.char_dev("dev/console", 0o600, 5, 1)?;
    let init =
        fs::read(init_script).with_context(|| format!("reading {}", init_script.display()))?;
    w.file("init", 0o755, &init)?;
    let busybox = fs::read(BUSYBOX).with_context(|| format!("reading {BUSYBOX}"))?;
    w.file("bin/busybox", 0o755, &busybox)?;
    let mut order = String::new();
    for m in &img.modules {
        let name = m
            .file_name()
            .and_then(|n| n.to_str())
            .context("module file name")?;
        w.file(&format!("modules/{name}"), 0o644, &fs::read(m)?)?;
        order.push_str(name);
        order.push('\n');
    }
    w.file("modules/order", 0o644, order.as_bytes())?;
    let cpio = w.finish()?;

    let tmp = out.with_extension("tmp");
    let file = fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let mut gz = Command::new("gzip")
        .args(["-n", "-1"])
        .stdin(Stdio::piped())
        .stdout(file)
        .spawn()
        .context("running gzip")?;
    {
        use std::io::Write;
        let mut stdin = gz.stdin.take().context("gzip stdin")?;
        stdin.write_all(&cpio).context("writing to gzip")?;
    }
    let st = gz.wait()?;
    ensure!(st.success(), "gzip failed: {st}");
    fs::rename(&tmp, out)?;
    Ok(())
}

/// Picks `linux-image-<version>-amd64` out of `apt-cache depends linux-image-amd64`.
fn parse_kernel_dependency(text: &str) -> Option<String> {
    text.lines()
        .filter_map(|l| l.trim().strip_prefix("Depends:"))
        .map(str::trim)
        .find(|p| {
            p.strip_prefix("linux-image-").is_some_and(|v| {
                v.starts_with(|c: char| c.is_ascii_digit()) && v.ends_with("-amd64")
            })
        })
        .map(str::to_owned)
}

/// Module name as the kernel spells it: file stem with `-` folded to `_`.
fn module_name(path: &str) -> String {
    let file = path.rsplit('/').next().unwrap_or(path);
    let stem = file.split(".ko").next().unwrap_or(file);
    stem.replace('-', "_")
}

/// Reads a module file as the kernel would see it, decompressing `.ko.xz` /
/// `.ko.zst` on the host (busybox insmod only takes plain ELF).
fn read_module(path: &Path) -> Result<Vec<u8>> {
    let s = path.to_string_lossy();
    let tool = if s.ends_with(".ko") {
        return fs::read(path).with_context(|| format!("reading {s}"));
    } else if s.ends_with(".ko.xz") {
        "xz"
    } else if s.ends_with(".ko.zst") {
        "zstd"
    } else {
        bail!("unknown module compression: {s}");
    };
    let out = Command::new(tool)
        .arg("-dc")
        .arg(path)
        .output()
        .with_context(|| format!("running {tool} to decompress {s}"))?;
    ensure!(
        out.status.success(),
        "{tool} -dc {s} failed: {}",
        out.status
    );
    Ok(out.stdout)
}

/// The `depends=` list of a module's `.modinfo` (the data `depmod` itself
/// uses; the .deb ships no modules.dep because depmod runs at install time).
fn modinfo_depends(ko: &[u8]) -> Vec<String> {
    const KEY: &[u8] = b"\0depends=";
    let Some(at) = ko.windows(KEY.len()).position(|w| w == KEY) else {
        return Vec::new();
    };
    let rest = &ko[at + KEY.len()..];
    let end = rest.iter().position(|&b| b == 0).unwrap_or(rest.len());
    String::from_utf8_lossy(&rest[..end])
        .split(',')
        .filter(|d| !d.is_empty())
        .map(module_name)
        .collect()
}

/// Maps module name to its file (relative path) for every module under `dir`.
fn index_modules(dir: &Path) -> Result<BTreeMap<String, PathBuf>> {
    let mut index = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).with_context(|| format!("listing {}", d.display()))? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.to_string_lossy().contains(".ko") {
                let name = module_name(&p.to_string_lossy());
                index.insert(name, p);
            }
        }
    }
    Ok(index)
}

/// A module to load: its kernel name and decompressed contents.
struct Module {
    name: String,
    data: Vec<u8>,
}

/// Resolves `wanted` and their dependencies into load order (dependencies
/// first, each once). `lookup` returns a module's contents, or `None` if it is
/// not a loadable module; wanted modules that are built in (`builtin`) are skipped.
fn load_order(
    wanted: &[&str],
    builtin: &BTreeSet<String>,
    mut lookup: impl FnMut(&str) -> Result<Option<Vec<u8>>>,
) -> Result<Vec<Module>> {
    fn visit(
        name: &str,
        lookup: &mut dyn FnMut(&str) -> Result<Option<Vec<u8>>>,
        builtin: &BTreeSet<String>,
        stack: &mut Vec<String>,
        order: &mut Vec<Module>,
    ) -> Result<()> {
        if order.iter().any(|m| m.name == name) || builtin.contains(name) {
            return Ok(());
        }
        ensure!(
            !stack.iter().any(|s| s == name),
            "module dependency cycle: {} -> {name}",
            stack.join(" -> ")
        );
        let data = lookup(name)?
            .with_context(|| format!("module {name} is neither a module file nor built in"))?;
        stack.push(name.to_owned());
        for d in modinfo_depends(&data) {
            visit(&d, lookup, builtin, stack, order)?;
        }
        stack.pop();
        order.push(Module {
            name: name.to_owned(),
            data,
        });
        Ok(())
    }
    let mut order = Vec::new();
    for w in wanted {
        visit(
            &module_name(w),
            &mut lookup,
            builtin,
            &mut Vec::new(),
            &mut order,
        )?;
    }
    Ok(order)
}

fn find_module_dir(root: &Path) -> Result<PathBuf> {
    for base in ["lib/modules", "usr/lib/modules"] {
        let dir = root.join(base);
        let Ok(rd) = fs::read_dir(&dir) else { continue };
        for e in rd {
            let p = e?.path();
            if p.join("kernel").is_dir() {
                return Ok(p);
            }
        }
    }
    bail!("no lib/modules/<release>/kernel in {}", root.display())
}

fn find_deb(dir: &Path, pkg: &str) -> Result<Option<PathBuf>> {
    let prefix = format!("{pkg}_");
    for e in fs::read_dir(dir)? {
        let p = e?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if name.starts_with(&prefix) && name.ends_with(".deb") {
            return Ok(Some(p));
        }
    }
    Ok(None)
}

fn command_exists(cmd: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join(cmd).is_file()))
}

fn package_installed(pkg: &str) -> bool {
    Command::new("dpkg-query")
        .args(["-W", "-f=${db:Status-Abbrev}", pkg])
        .output()
        .is_ok_and(|o| o.status.success() && o.stdout.starts_with(b"ii"))
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| o.stdout.trim_ascii() == b"0")
}

fn remove_dir_if_exists(d: &Path) -> Result<()> {
    match fs::remove_dir_all(d) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("removing {}", d.display())),
    }
}

fn run_checked(cmd: &mut Command) -> Result<()> {
    let out = cmd.output().with_context(|| format!("running {cmd:?}"))?;
    ensure!(
        out.status.success(),
        "{cmd:?} failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(())
}

/// Last `n` lines of a text file (lossy), for error messages.
pub(crate) fn tail(path: &Path, n: usize) -> String {
    let text = fs::read(path)
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .unwrap_or_else(|e| format!("<cannot read {}: {e}>", path.display()));
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fake module: just enough of a .modinfo for `modinfo_depends`.
    fn ko(depends: &str) -> Vec<u8> {
        format!("\x7fELF...\0license=GPL\0depends={depends}\0name=x\0").into_bytes()
    }

    fn fake_tree(name: &str) -> Result<Option<Vec<u8>>> {
        Ok(match name {
            "can" | "can_dev" | "virtio" | "virtio_ring" | "9pnet" => Some(ko("")),
            "can_raw" => Some(ko("can")),
            "vcan" => Some(ko("can-dev")),
            "9pnet_virtio" => Some(ko("virtio_ring,9pnet,virtio")),
            _ => None,
        })
    }

    fn names(order: &[Module]) -> Vec<&str> {
        order.iter().map(|m| m.name.as_str()).collect()
    }

    #[test]
    fn dependencies_load_before_dependants_and_once() {
        let order = load_order(
            &["can-raw", "can", "vcan", "9pnet_virtio"],
            &BTreeSet::new(),
            fake_tree,
        )
        .expect("resolvable");
        assert_eq!(
            names(&order),
            [
                "can",
                "can_raw",
                "can_dev",
                "vcan",
                "virtio_ring",
                "9pnet",
                "virtio",
                "9pnet_virtio"
            ]
        );
    }

    #[test]
    fn builtin_modules_are_skipped_and_unknown_ones_rejected() {
        let builtin: BTreeSet<String> = ["can_dev".to_owned()].into();
        let order = load_order(&["vcan"], &builtin, fake_tree).expect("resolvable");
        assert_eq!(names(&order), ["vcan"]);
        let err = load_order(&["nope"], &builtin, fake_tree)
            .err()
            .expect("unknown module");
        assert!(err.to_string().contains("nope"), "{err}");
    }

    #[test]
    fn modinfo_depends_reads_the_nul_delimited_field() {
        assert_eq!(
            modinfo_depends(&ko("9pnet,fscache,netfs")),
            ["9pnet", "fscache", "netfs"]
        );
        assert!(modinfo_depends(&ko("")).is_empty());
        assert!(modinfo_depends(b"no modinfo here").is_empty());
    }

    #[test]
    fn module_names_fold_dashes_and_drop_suffixes() {
        assert_eq!(module_name("kernel/net/can/can-raw.ko.xz"), "can_raw");
        assert_eq!(module_name("kernel/fs/9p/9p.ko"), "9p");
    }

    #[test]
    fn kernel_dependency_is_the_versioned_image() {
        let text = "linux-image-amd64\n  Depends: linux-image-6.1.0-58-amd64\n";
        assert_eq!(
            parse_kernel_dependency(text).as_deref(),
            Some("linux-image-6.1.0-58-amd64")
        );
        assert_eq!(parse_kernel_dependency("linux-image-amd64\n"), None);
    }
}
