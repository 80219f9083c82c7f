// A lock-step trial's recording: the channels and schemas of the live Foxglove stream in one
// MCAP file, paced on the simulated clock exactly as `run --record` paces them on the steady
// one. Written synchronously by the trial's own thread: a trial is not real time, so nothing is
// ever dropped. The file is written as `<path>.partial` and renamed to `path` when close()
// finishes it; one destroyed without close() deletes its partial file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/status.h"
#include "pipeline/realtime_runner.h"
#include "record/mcap_writer.h"
#include "server/foxglove_channels.h"

namespace needlepick::evaluation {

class TrialRecording {
 public:
  /// Creates the file and declares every channel. `epoch_ns` is the wall time (ns since the
  /// Unix epoch) that simulated time 0 is stamped as. Error naming the path when it cannot be
  /// written.
  static Result<std::unique_ptr<TrialRecording>> open(const std::filesystem::path& path,
                                                      const server::TelemetryContext& context,
                                                      std::vector<std::array<Vector3, 4>> boards_R,
                                                      std::uint64_t epoch_ns);
  ~TrialRecording();
  TrialRecording(const TrialRecording&) = delete;
  TrialRecording& operator=(const TrialRecording&) = delete;

  /// Whether a tick at `now` records anything (20 Hz; the snapshots need not be made else).
  bool due(Timestamp now) const { return now >= next_tick_; }
  /// Records the channels due at `now` showing these snapshots.
  void tick(Timestamp now, const pipeline::RobotSnapshot& robot,
            const pipeline::PerceivedSnapshot& perceived, const pipeline::TaskSnapshot& task);
  /// Records one /log message (a task event) at `stamp` with its level ("info", "warning",
  /// "error").
  void log(Timestamp stamp, std::string_view level, const std::string& message);

  /// Finishes the file and renames it to its path; the first write error otherwise (the
  /// unfinished file is then deleted). Idempotent.
  Status close();

  const std::filesystem::path& path() const { return path_; }
  std::uint64_t messages() const { return writer_.stats().messages; }

 private:
  TrialRecording(std::filesystem::path path, const server::TelemetryContext& context,
                 std::vector<std::array<Vector3, 4>> boards_R, std::uint64_t epoch_ns);
  void write(int channel_id, std::uint64_t ns, const std::string& payload);

  std::filesystem::path path_, partial_path_;
  record::McapWriter writer_;
  std::vector<std::uint16_t> channel_ids_;  // by Foxglove channel id − 1
  std::vector<std::uint32_t> sequence_;
  std::uint64_t epoch_ns_ = 0;
  server::FoxgloveChannelBuilder builder_;
  server::FoxglovePacer pacer_;
  Timestamp next_tick_{0};
  Status error_;
  bool closed_ = false;
};

}  // namespace needlepick::evaluation
