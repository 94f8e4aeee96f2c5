// "Nothing lost": an interrupted run (SIGINT, SIGTERM), a full disk (an LD_PRELOAD shim that
// makes write() fail with ENOSPC, and a real 256 KB tmpfs when mount works) and a file-size
// limit (ulimit -f) leave no partial output and never damage an existing file of the output's
// name; the error says what happened. Each output ScanForge writes is covered: the mesh, the
// saved volume (.npy + .json) and the re-extracted mesh of `scanforge mesh`; all outputs of one
// run (reconstruct, scan) are one unit, and an interrupted simulate leaves no temporary folder.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <fcntl.h>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <thread>

#include "common/test_util.hpp"
#include "image/test_writers.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

std::string read(const fs::path& p) { return sftest::read_bytes(p); }

/// A simulated capture and its suggested box, made once for the file.
struct Scene {
  sftest::TempDir dir{"sf-lost-scene"};
  fs::path capture = dir / "spot";
  fs::path volume = dir / "saved.npy";
  std::string box;
  std::string error;
  Scene() {
    std::string out;
    const std::string cli = sftest::cli_path().string();
    int rc = sftest::run_command(cli + " simulate " + (sftest::source_dir() / "data" / "spot.obj").string() + " -o " +
                                     capture.string() + " --size 0.2 --frames 40 --seed 5 -q",
                                 &out);
    if (rc != 0) {
      error = "simulate failed: " + out;
      return;
    }
    std::ifstream in(capture / "scanforge_sim.json");
    box = nlohmann::json::parse(in)["suggested_box"].get<std::string>();
    rc = sftest::run_command(cli + " reconstruct " + capture.string() + " -o " + (dir / "ref.stl").string() + " --box " +
                                 box + " --save-volume " + volume.string() + " -q",
                             &out);
    if (rc != 0) error = "reference reconstruct failed: " + out;
  }
};
Scene& scene() {
  static Scene s;
  return s;
}

/// The write-fault shim (tests/hostile/write_fault_shim.c), compiled once; empty if no C compiler.
const fs::path& shim() {
  static sftest::TempDir dir("sf-shim");
  static fs::path so;
  static bool tried = false;
  if (!tried) {
    tried = true;
    fs::path out = dir / "write_fault_shim.so";
    std::string log;
    const fs::path src = sftest::source_dir() / "tests" / "hostile" / "write_fault_shim.c";
    if (sftest::run_command("cc -shared -fPIC -O1 -o " + out.string() + " " + src.string() + " -ldl", &log) == 0)
      so = out;
  }
  return so;
}

/// Files a run may have left: ScanForge's temporaries are named .NAME.tmp-PID-N.
std::vector<fs::path> leftovers(const fs::path& dir) {
  std::vector<fs::path> v;
  for (auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().find(".tmp-") != std::string::npos) v.push_back(e.path());
  return v;
}

/// Existing files that must survive a failed run byte for byte.
struct Precious {
  std::map<fs::path, std::string> files;
  void add(const fs::path& p) {
    const std::string content = "PRECIOUS " + p.filename().string() + ": an earlier result the user keeps\n";
    sftest::write_bytes(p, content);
    files[p] = content;
  }
  void expect_untouched() const {
    for (const auto& [p, content] : files) {
      ASSERT_TRUE(fs::exists(p)) << p << " was deleted";
      EXPECT_EQ(read(p), content) << p << " was damaged";
    }
  }
};

struct Outcome {
  int status = 0;  // as from waitpid
  std::string err;
  bool exited(int code) const { return WIFEXITED(status) && WEXITSTATUS(status) == code; }
  bool killed_by(int sig) const { return WIFSIGNALED(status) && WTERMSIG(status) == sig; }
  std::string describe() const {
    std::string s = WIFEXITED(status) ? "exit " + std::to_string(WEXITSTATUS(status))
                                      : WIFSIGNALED(status) ? "signal " + std::to_string(WTERMSIG(status)) : "?";
    return s + "; stderr: " + err;
  }
};

/// Starts the CLI with `args` and extra environment; `on_running(pid)` runs while it does
/// (e.g. to send a signal); returns how it ended.
Outcome run_cli(const std::vector<std::string>& args, const std::map<std::string, std::string>& env,
            const std::function<void(pid_t)>& on_running = {}) {
  sftest::TempDir errdir("sf-lost-err");
  const fs::path errfile = errdir / "stderr.txt";
  std::vector<std::string> argv_s = {sftest::cli_path().string()};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  pid_t pid = ::fork();
  if (pid == 0) {
    for (const auto& [k, v] : env) ::setenv(k.c_str(), v.c_str(), 1);
    // A preloaded shim must not upset AddressSanitizer's library-order check.
    const char* asan = ::getenv("ASAN_OPTIONS");
    std::string a = std::string(asan ? asan : "") + (asan && *asan ? ":" : "") + "verify_asan_link_order=0";
    ::setenv("ASAN_OPTIONS", a.c_str(), 1);
    int fd = ::open(errfile.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 2);
    int null = ::open("/dev/null", O_WRONLY);
    ::dup2(null, 1);
    std::vector<char*> argv;
    for (auto& s : argv_s) argv.push_back(s.data());
    argv.push_back(nullptr);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  if (on_running) on_running(pid);
  Outcome r;
  ::waitpid(pid, &r.status, 0);
  r.err = read(errfile);
  return r;
}

/// Waits until a ScanForge temporary for `name` exists in `dir` (the write is in progress).
bool wait_for_temporary(const fs::path& dir, const std::string& name, pid_t pid, std::chrono::seconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    for (const auto& p : leftovers(dir))
      if (p.filename().string().rfind("." + name + ".tmp-", 0) == 0) return true;
    // Ended already (a zombie, not reaped here so that the caller still gets its status)?
    std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
    std::string line;
    std::getline(stat, line);
    const std::size_t paren = line.rfind(')');
    if (paren != std::string::npos && paren + 2 < line.size() && line[paren + 2] == 'Z') return false;
    std::this_thread::sleep_for(2ms);
  }
  return false;
}

std::vector<std::string> reconstruct_args(const fs::path& out, const std::vector<std::string>& more = {}) {
  std::vector<std::string> a = {"reconstruct", scene().capture.string(), "-o", out.string(), "--box", scene().box, "-q"};
  a.insert(a.end(), more.begin(), more.end());
  return a;
}

#define SF_NEED_SCENE() \
  if (!scene().error.empty()) FAIL() << scene().error

/// Interrupts a run while it writes `name` (kept slow by the shim) and checks nothing is lost.
void interrupt_mid_write(int sig, const std::vector<std::string>& args, const fs::path& outdir, const std::string& name,
                         const Precious& precious) {
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  bool saw_temporary = false;
  Outcome r = run_cli(args,
                  {{"LD_PRELOAD", shim().string()},
                   {"SF_FAULT_DIR", outdir.string()},
                   {"SF_FAULT_MODE", "slow"},
                   {"SF_FAULT_SLEEP_MS", "40"}},
                  [&](pid_t pid) {
                    saw_temporary = wait_for_temporary(outdir, name, pid, 600s);
                    std::this_thread::sleep_for(60ms);  // a few writes into the temporary
                    ::kill(pid, sig);
                  });
  EXPECT_TRUE(saw_temporary) << "the write of " << name << " was never observed";
  EXPECT_TRUE(r.killed_by(sig) || r.exited(130)) << r.describe();
  EXPECT_NE(r.err.find(sig == SIGINT ? "interrupted (SIGINT)" : "terminated (SIGTERM)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("no output was written"), std::string::npos) << r.err;
  precious.expect_untouched();
  EXPECT_TRUE(leftovers(outdir).empty()) << leftovers(outdir).front();
}

}  // namespace

TEST(NothingLost, SigintWhileWritingTheMeshKeepsTheOldFile) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "spot.stl");
  interrupt_mid_write(SIGINT, reconstruct_args(out / "spot.stl"), out.path(), "spot.stl", keep);
}

TEST(NothingLost, SigtermWhileWritingTheMeshKeepsTheOldFile) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "spot.obj");
  keep.add(out / "report.json");
  interrupt_mid_write(SIGTERM, reconstruct_args(out / "spot.obj", {"--report", (out / "report.json").string()}),
                      out.path(), "spot.obj", keep);
}

TEST(NothingLost, SigintWhileSavingTheVolumeKeepsTheOldVolumeAndMesh) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "v.npy");
  keep.add(out / "v.json");
  keep.add(out / "spot.ply");
  interrupt_mid_write(SIGINT, reconstruct_args(out / "spot.ply", {"--save-volume", (out / "v.npy").string()}),
                      out.path(), "v.npy", keep);
}

TEST(NothingLost, SigtermWhileRemeshingKeepsTheOldFile) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "re.stl");
  interrupt_mid_write(SIGTERM, {"mesh", scene().volume.string(), "-o", (out / "re.stl").string()}, out.path(), "re.stl",
                      keep);
}

TEST(NothingLost, SignalEarlyInTheRunLeavesNothing) {
  SF_NEED_SCENE();
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  for (int sig : {SIGINT, SIGTERM}) {
    sftest::TempDir out("sf-lost");
    Precious keep;
    keep.add(out / "spot.stl");
    // The shim slows the final write so the run cannot finish before the signal lands.
    Outcome r = run_cli(reconstruct_args(out / "spot.stl"),
                    {{"LD_PRELOAD", shim().string()}, {"SF_FAULT_DIR", out.path().string()}, {"SF_FAULT_MODE", "slow"}},
                    [&](pid_t pid) {
                      std::this_thread::sleep_for(150ms);
                      ::kill(pid, sig);
                    });
    EXPECT_TRUE(r.killed_by(sig) || r.exited(130)) << r.describe();
    keep.expect_untouched();
    EXPECT_TRUE(leftovers(out.path()).empty());
  }
}

TEST(NothingLost, FullDiskViaShimGivesAClearErrorAndKeepsTheOldFiles) {
  SF_NEED_SCENE();
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  struct Variant {
    std::string label;
    std::vector<std::string> args;
    std::vector<std::string> keep;
    std::string failing;  // the output the error must name
  };
  for (const std::string after : {"0", "20000"}) {  // full from the first byte, and full mid-file
    sftest::TempDir out("sf-lost");
    const auto o = [&](const char* n) { return (out / n).string(); };
    const std::vector<Variant> variants = {
        {"mesh", reconstruct_args(o("spot.stl")), {"spot.stl"}, "spot.stl"},
        {"saved volume", reconstruct_args(o("spot2.stl"), {"--save-volume", o("v.npy")}), {"spot2.stl", "v.npy", "v.json"},
         "v.npy"},
        {"remesh", {"mesh", scene().volume.string(), "-o", o("re.obj")}, {"re.obj"}, "re.obj"}};
    for (const Variant& v : variants) {
      SCOPED_TRACE(v.label + ", disk full after " + after + " bytes");
      Precious keep;
      for (const auto& k : v.keep) keep.add(out / k);
      Outcome r = run_cli(v.args, {{"LD_PRELOAD", shim().string()},
                               {"SF_FAULT_DIR", out.path().string()},
                               {"SF_FAULT_MODE", "enospc"},
                               {"SF_FAULT_AFTER", after}});
      EXPECT_TRUE(r.exited(4)) << r.describe();
      EXPECT_NE(r.err.find("scanforge: error: " + o(v.failing.c_str())), std::string::npos) << r.err;
      EXPECT_NE(r.err.find("the disk is full"), std::string::npos) << r.err;
      keep.expect_untouched();
      EXPECT_TRUE(leftovers(out.path()).empty());
    }
  }
}

TEST(NothingLost, RealFullTmpfsGivesAClearErrorAndKeepsTheOldFile) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost");
  const fs::path mnt = out / "small-disk";
  fs::create_directories(mnt);
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=256k") != 0)
    GTEST_SKIP() << "cannot mount a tmpfs here (" << std::strerror(errno) << "); the LD_PRELOAD shim test covers ENOSPC";
  struct Unmount {
    fs::path p;
    ~Unmount() { ::umount2(p.c_str(), MNT_DETACH); }
  } unmount{mnt};
  Precious keep;
  keep.add(mnt / "spot.stl");
  Outcome r = run_cli(reconstruct_args(mnt / "spot.stl"), {});
  EXPECT_TRUE(r.exited(4)) << r.describe();
  EXPECT_NE(r.err.find("the disk is full"), std::string::npos) << r.err;
  keep.expect_untouched();
  EXPECT_TRUE(leftovers(mnt).empty());
  // The failed run released its space: the disk holds only the kept file.
  std::size_t files = 0;
  for (auto& e : fs::directory_iterator(mnt)) files += e.is_regular_file();
  EXPECT_EQ(files, 1u);
}

TEST(NothingLost, FileSizeLimitGivesAClearErrorAndKeepsTheOldFiles) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "spot.stl");
  keep.add(out / "re.ply");
  const std::string cli = sftest::cli_path().string();
  std::string output;
  // 64 KB: far below the mesh (megabytes), above what a small file needs.
  int rc = sftest::run_command("bash -c 'ulimit -f 64; exec " + cli + " reconstruct " + scene().capture.string() + " -o " +
                                   (out / "spot.stl").string() + " --box " + scene().box + " -q'",
                               &output);
  EXPECT_EQ(rc, 4) << output;
  EXPECT_NE(output.find("the file-size limit (ulimit -f) was reached"), std::string::npos) << output;
  rc = sftest::run_command("bash -c 'ulimit -f 64; exec " + cli + " mesh " + scene().volume.string() + " -o " +
                               (out / "re.ply").string() + "'",
                           &output);
  EXPECT_EQ(rc, 4) << output;
  EXPECT_NE(output.find("the file-size limit (ulimit -f) was reached"), std::string::npos) << output;
  keep.expect_untouched();
  EXPECT_TRUE(leftovers(out.path()).empty());
}

TEST(NothingLost, SigintWhileWritingTheSidecarKeepsTheOldVolumePair) {
  // The .npy is written first; a signal during the .json must not leave a new .npy beside the
  // old .json (a pair that would load the new voxels with the old geometry).
  SF_NEED_SCENE();
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "v.npy");
  keep.add(out / "v.json");
  bool saw_temporary = false;
  Outcome r = run_cli({"reconstruct", scene().capture.string(), "-o", (out / "m.stl").string(), "--box", scene().box,
                       "--save-volume", (out / "v.npy").string(), "-q"},
                      {{"LD_PRELOAD", shim().string()},
                       {"SF_FAULT_DIR", out.path().string()},
                       {"SF_FAULT_MODE", "slow"},
                       {"SF_FAULT_SLEEP_MS", "3"},
                       {"SF_FAULT_SLOW_NAME", ".v.json.tmp-"},
                       {"SF_FAULT_SLOW_NAME_MS", "2000"}},
                      [&](pid_t pid) {
                        saw_temporary = wait_for_temporary(out.path(), "v.json", pid, 600s);
                        ::kill(pid, SIGINT);
                      });
  EXPECT_TRUE(saw_temporary) << "the write of v.json was never observed";
  EXPECT_TRUE(r.killed_by(SIGINT) || r.exited(130)) << r.describe();
  keep.expect_untouched();
  EXPECT_TRUE(leftovers(out.path()).empty()) << leftovers(out.path()).front();
  EXPECT_FALSE(fs::exists(out / "m.stl"));
}

TEST(NothingLost, OutputTransactionReplacesAllOrNothing) {
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "a.txt");
  keep.add(out / "b.txt");
  {
    scanforge::io::OutputTransaction tx;
    scanforge::io::write_file_atomic(out / "a.txt", "new a\n");
    // Staged, not yet in place: the old file is still there, the new one is a temporary.
    EXPECT_EQ(read(out / "a.txt").rfind("PRECIOUS", 0), 0u);
    EXPECT_EQ(leftovers(out.path()).size(), 1u);
    try {
      scanforge::io::AtomicFile b(out / "b.txt");
      b.write("new b, half writ");
      throw std::runtime_error("the run fails before b.txt is complete");
    } catch (const std::runtime_error&) {
    }
    // tx abandoned here: a.txt must not be replaced either.
  }
  keep.expect_untouched();
  EXPECT_TRUE(leftovers(out.path()).empty());
  {
    scanforge::io::OutputTransaction tx;
    scanforge::io::write_file_atomic(out / "a.txt", "new a\n");
    {
      scanforge::io::OutputTransaction inner;  // joins the outer one
      scanforge::io::write_file_atomic(out / "b.txt", "new b\n");
      inner.commit();
    }
    EXPECT_EQ(read(out / "b.txt").rfind("PRECIOUS", 0), 0u) << "an inner commit renamed early";
    tx.commit();
  }
  EXPECT_EQ(read(out / "a.txt"), "new a\n");
  EXPECT_EQ(read(out / "b.txt"), "new b\n");
  EXPECT_TRUE(leftovers(out.path()).empty());
}

// ---------------------------------------------------------------------------------------------
// All outputs of one run are one unit (io::OutputTransaction in reconstruct and scan): an
// interrupted or failing run replaces none of them, a successful one replaces all of them.

namespace {

/// Every ScanForge temporary under `dir`, at any depth (simulate's hidden folders included).
std::vector<fs::path> leftovers_deep(const fs::path& dir) {
  std::vector<fs::path> v;
  for (auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().filename().string().find(".tmp-") != std::string::npos) v.push_back(e.path());
  return v;
}

/// The four outputs of `reconstruct --report --save-volume`, existing before the run.
struct ReconstructOutputs {
  fs::path mesh, report, npy, sidecar;
  Precious keep;
  explicit ReconstructOutputs(const fs::path& dir, const fs::path& report_dir = {})
      : mesh(dir / "spot.stl"),
        report((report_dir.empty() ? dir : report_dir) / "r.json"),
        npy(dir / "v.npy"),
        sidecar(dir / "v.json") {
    for (const fs::path& p : {mesh, report, npy, sidecar}) keep.add(p);
  }
  std::vector<std::string> args() const {
    return reconstruct_args(mesh, {"--report", report.string(), "--save-volume", npy.string()});
  }
};

/// Interrupts `reconstruct --report --save-volume` while it writes the output named `slow_name`
/// (its writes made slow by the shim); every old output must be left byte-identical.
void interrupt_reconstruct_during(int sig, const std::string& slow_name) {
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  sftest::TempDir out("sf-lost-unit");
  ReconstructOutputs o(out.path());
  bool saw_temporary = false;
  Outcome r = run_cli(o.args(),
                      {{"LD_PRELOAD", shim().string()},
                       {"SF_FAULT_DIR", out.path().string()},
                       {"SF_FAULT_MODE", "slow"},
                       {"SF_FAULT_SLEEP_MS", "0"},
                       {"SF_FAULT_SLOW_NAME", "." + slow_name + ".tmp-"},
                       {"SF_FAULT_SLOW_NAME_MS", "3000"}},
                      [&](pid_t pid) {
                        saw_temporary = wait_for_temporary(out.path(), slow_name, pid, 600s);
                        std::this_thread::sleep_for(100ms);
                        ::kill(pid, sig);
                      });
  EXPECT_TRUE(saw_temporary) << "the write of " << slow_name << " was never observed";
  EXPECT_TRUE(r.killed_by(sig) || r.exited(130)) << r.describe();
  o.keep.expect_untouched();
  EXPECT_TRUE(leftovers(out.path()).empty()) << leftovers(out.path()).front();
}

}  // namespace

TEST(NothingLost, SigintWhileWritingTheReportKeepsEveryOldOutput) {
  // The report is written last: without one transaction, the new mesh and volume would already
  // be in place beside the old report.
  SF_NEED_SCENE();
  interrupt_reconstruct_during(SIGINT, "r.json");
}

TEST(NothingLost, SigtermWhileWritingTheMeshKeepsTheOldVolumeAndReport) {
  // The volume is saved before the mesh is extracted and written.
  SF_NEED_SCENE();
  interrupt_reconstruct_during(SIGTERM, "spot.stl");
}

TEST(NothingLost, FailingReportWriteKeepsEveryOldOutput) {
  // The disk holding the report is full (the shim's ENOSPC for that folder only): the run fails
  // with exit code 4 after the mesh and the volume were written, and must replace none of them.
  SF_NEED_SCENE();
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  sftest::TempDir out("sf-lost-unit"), full("sf-lost-full");
  ReconstructOutputs o(out.path(), full.path());
  Outcome r = run_cli(o.args(), {{"LD_PRELOAD", shim().string()},
                                 {"SF_FAULT_DIR", full.path().string()},
                                 {"SF_FAULT_MODE", "enospc"},
                                 {"SF_FAULT_AFTER", "10"}});
  EXPECT_TRUE(r.exited(4)) << r.describe();
  EXPECT_NE(r.err.find("scanforge: error: " + o.report.string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("the disk is full"), std::string::npos) << r.err;
  o.keep.expect_untouched();
  EXPECT_TRUE(leftovers(out.path()).empty()) << leftovers(out.path()).front();
  EXPECT_TRUE(leftovers(full.path()).empty()) << leftovers(full.path()).front();
}

TEST(NothingLost, SuccessfulReconstructReplacesEveryOutput) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost-unit");
  ReconstructOutputs o(out.path());
  Outcome r = run_cli(o.args(), {});
  ASSERT_TRUE(r.exited(0)) << r.describe();
  for (const auto& [p, old] : o.keep.files) EXPECT_NE(read(p), old) << p << " was not replaced";
  EXPECT_GT(fs::file_size(o.mesh), 84u);
  EXPECT_EQ(read(o.npy).substr(0, 6), "\x93NUMPY");
  EXPECT_TRUE(nlohmann::json::accept(read(o.sidecar))) << "the sidecar is not JSON";
  EXPECT_EQ(nlohmann::json::parse(read(o.report))["output"].get<std::string>(), o.mesh.string());
  EXPECT_TRUE(leftovers(out.path()).empty()) << leftovers(out.path()).front();
}

TEST(NothingLost, ScanInterruptedWhileWritingTheReportKeepsMeshAndEvents) {
  // scan writes the mesh, then the report, then commits the events file.
  SF_NEED_SCENE();
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  sftest::TempDir out("sf-lost-unit");
  Precious keep;
  for (const char* n : {"scan.stl", "scan.json", "events.jsonl"}) keep.add(out / n);
  const std::vector<std::string> args = {"scan", scene().capture.string(), "-o", (out / "scan.stl").string(),
                                         "--report", (out / "scan.json").string(), "--events",
                                         (out / "events.jsonl").string(), "--force", "--min-frames", "5", "-q"};
  bool saw_temporary = false;
  Outcome r = run_cli(args,
                      {{"LD_PRELOAD", shim().string()},
                       {"SF_FAULT_DIR", out.path().string()},
                       {"SF_FAULT_MODE", "slow"},
                       {"SF_FAULT_SLEEP_MS", "0"},
                       {"SF_FAULT_SLOW_NAME", ".scan.json.tmp-"},
                       {"SF_FAULT_SLOW_NAME_MS", "3000"}},
                      [&](pid_t pid) {
                        saw_temporary = wait_for_temporary(out.path(), "scan.json", pid, 600s);
                        std::this_thread::sleep_for(100ms);
                        ::kill(pid, SIGINT);
                      });
  EXPECT_TRUE(saw_temporary) << "the write of scan.json was never observed";
  EXPECT_TRUE(r.killed_by(SIGINT) || r.exited(130)) << r.describe();
  keep.expect_untouched();
  EXPECT_TRUE(leftovers(out.path()).empty()) << leftovers(out.path()).front();

  // The same run uninterrupted replaces all three.
  r = run_cli(args, {});
  ASSERT_TRUE(r.exited(0)) << r.describe();
  for (const auto& [p, old] : keep.files) EXPECT_NE(read(p), old) << p << " was not replaced";
  EXPECT_EQ(nlohmann::json::parse(read(out / "scan.json"))["phase"], "complete");
  EXPECT_TRUE(leftovers(out.path()).empty());
}

TEST(NothingLost, InterruptedSimulateLeavesNoTemporaryFolder) {
  SF_NEED_SCENE();
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  for (int sig : {SIGINT, SIGTERM}) {
    sftest::TempDir out("sf-lost-sim");
    bool saw_temporary = false;
    Outcome r = run_cli({"simulate", (sftest::source_dir() / "data" / "spot.obj").string(), "-o",
                         (out / "cap").string(), "--frames", "40", "-q"},
                        {{"LD_PRELOAD", shim().string()},
                         {"SF_FAULT_DIR", out.path().string()},
                         {"SF_FAULT_MODE", "slow"},
                         {"SF_FAULT_SLEEP_MS", "30"}},
                        [&](pid_t pid) {
                          saw_temporary = wait_for_temporary(out.path(), "cap", pid, 600s);
                          std::this_thread::sleep_for(300ms);  // some frames written into it
                          ::kill(pid, sig);
                        });
    EXPECT_TRUE(saw_temporary) << "simulate's temporary folder was never observed";
    EXPECT_TRUE(r.killed_by(sig) || r.exited(130)) << r.describe();
    EXPECT_FALSE(fs::exists(out / "cap"));
    const auto left = leftovers_deep(out.path());
    EXPECT_TRUE(left.empty()) << left.front();
  }
}

/// A signal in the instant after a temporary came into existence (held there by the shim),
/// before the run did anything else with it, must still remove it.
void interrupt_just_after_creating(const std::vector<std::string>& args, const fs::path& outdir,
                                   const std::string& name) {
  if (shim().empty()) GTEST_SKIP() << "no C compiler (cc) to build the write-fault shim";
  bool saw_temporary = false;
  Outcome r = run_cli(args,
                      {{"LD_PRELOAD", shim().string()},
                       {"SF_FAULT_DIR", outdir.string()},
                       {"SF_FAULT_CREATED_NAME", "." + name + ".tmp-"},
                       {"SF_FAULT_CREATED_MS", "3000"}},
                      [&](pid_t pid) {
                        saw_temporary = wait_for_temporary(outdir, name, pid, 600s);
                        ::kill(pid, SIGINT);
                      });
  EXPECT_TRUE(saw_temporary) << "the temporary for " << name << " was never observed";
  EXPECT_TRUE(r.killed_by(SIGINT) || r.exited(130)) << r.describe();
  const auto left = leftovers_deep(outdir);
  EXPECT_TRUE(left.empty()) << left.front();
}

TEST(NothingLost, SignalJustAfterATemporaryFileIsCreatedLeavesNothing) {
  SF_NEED_SCENE();
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "spot.stl");
  interrupt_just_after_creating(reconstruct_args(out / "spot.stl"), out.path(), "spot.stl");
  keep.expect_untouched();
}

TEST(NothingLost, SignalJustAfterATemporaryFolderIsCreatedLeavesNothing) {
  sftest::TempDir out("sf-lost-sim");
  interrupt_just_after_creating({"simulate", (sftest::source_dir() / "data" / "spot.obj").string(), "-o",
                                 (out / "cap").string(), "--frames", "20", "-q"},
                                out.path(), "cap");
  EXPECT_FALSE(fs::exists(out / "cap"));
}

TEST(NothingLost, OutputTransactionUndoesEarlierRenamesWhenOneFails) {
  // b.txt's staged temporary disappears before the commit: its rename fails after a.txt's
  // succeeded, and a.txt must be put back as it was; c.txt, new, must not appear.
  sftest::TempDir out("sf-lost");
  Precious keep;
  keep.add(out / "a.txt");
  keep.add(out / "b.txt");
  {
    scanforge::io::OutputTransaction tx;
    scanforge::io::write_file_atomic(out / "a.txt", "new a\n");
    scanforge::io::write_file_atomic(out / "b.txt", "new b\n");
    scanforge::io::write_file_atomic(out / "c.txt", "new c\n");
    for (const fs::path& p : leftovers(out.path()))
      if (p.filename().string().rfind(".b.txt.tmp-", 0) == 0) fs::remove(p);
    try {
      tx.commit();
      ADD_FAILURE() << "the commit succeeded without b.txt's temporary";
    } catch (const scanforge::Error& e) {
      EXPECT_NE(std::string(e.what()).find("b.txt"), std::string::npos) << e.what();
    }
  }
  keep.expect_untouched();
  EXPECT_FALSE(fs::exists(out / "c.txt"));
  EXPECT_TRUE(leftovers(out.path()).empty()) << leftovers(out.path()).front();
}
