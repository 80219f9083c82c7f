// A child process for integration tests, always ended with the test: the destructor sends
// SIGTERM, waits a few seconds and then SIGKILLs; the child also dies with its parent
// (PR_SET_PDEATHSIG) if the test binary crashes. Its stdout is captured; stderr is inherited so
// that its logs show in the test output.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace needlepick::testing {

class ChildProcess {
 public:
  ChildProcess(const std::string& path, const std::vector<std::string>& args) {
    std::vector<std::string> storage;
    storage.push_back(path);
    storage.insert(storage.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : storage) argv.push_back(a.data());
    argv.push_back(nullptr);

    int out[2];
    if (pipe2(out, O_CLOEXEC) != 0) throw std::runtime_error("pipe2 failed");
    const pid_t parent = getpid();
    pid_ = fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      // Child: only async-signal-safe calls until exec.
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (getppid() != parent) _exit(127);
      dup2(out[1], STDOUT_FILENO);
      execv(argv[0], argv.data());
      _exit(127);
    }
    close(out[1]);
    stdout_fd_ = out[0];
  }
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  ~ChildProcess() {
    if (!exit_code_) (void)terminate();
    if (stdout_fd_ >= 0) close(stdout_fd_);
  }

  /// True while the child has not exited.
  bool running() {
    if (exit_code_) return false;
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      record(status);
      return false;
    }
    return true;
  }

  /// Sends `sig` (e.g. SIGSTOP / SIGCONT to freeze and thaw it).
  void send_signal(int sig) {
    if (running()) kill(pid_, sig);
  }

  /// SIGTERM, then SIGKILL after `grace`. Returns the exit code (128 + signal if killed).
  int terminate(std::chrono::milliseconds grace = std::chrono::milliseconds(5000)) {
    if (!running()) return *exit_code_;
    kill(pid_, SIGTERM);
    const auto deadline = std::chrono::steady_clock::now() + grace;
    while (running() && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    if (running()) {
      kill(pid_, SIGKILL);
      int status = 0;
      waitpid(pid_, &status, 0);
      record(status);
    }
    return *exit_code_;
  }

  /// Waits for the child to exit by itself. nullopt on timeout.
  std::optional<int> wait(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (running() && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return exit_code_;
  }

  /// The next line the child writes on stdout (without the newline); nullopt on timeout or EOF.
  std::optional<std::string> read_line(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
      const std::size_t nl = stdout_.find('\n', line_start_);
      if (nl != std::string::npos) {
        std::string line = stdout_.substr(line_start_, nl - line_start_);
        line_start_ = nl + 1;
        return line;
      }
      if (stdout_fd_ < 0 || std::chrono::steady_clock::now() >= deadline) return std::nullopt;
      pollfd p{stdout_fd_, POLLIN, 0};
      if (poll(&p, 1, 20) > 0) {
        char buffer[4096];
        const ssize_t n = read(stdout_fd_, buffer, sizeof buffer);
        if (n <= 0) return std::nullopt;
        stdout_.append(buffer, static_cast<std::size_t>(n));
      }
    }
  }

  /// Everything the child wrote on stdout; complete once it has exited.
  const std::string& stdout_text() {
    if (exit_code_ && stdout_fd_ >= 0) {
      char buffer[4096];
      ssize_t n = 0;
      while ((n = read(stdout_fd_, buffer, sizeof buffer)) > 0) {
        stdout_.append(buffer, static_cast<std::size_t>(n));
      }
      close(stdout_fd_);
      stdout_fd_ = -1;
    }
    return stdout_;
  }

 private:
  void record(int status) {
    exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }

  pid_t pid_ = -1;
  int stdout_fd_ = -1;
  std::string stdout_;
  std::size_t line_start_ = 0;
  std::optional<int> exit_code_;
};

}  // namespace needlepick::testing
