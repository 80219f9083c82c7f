#include "evaluation/trial_recording.h"

#include <system_error>
#include <utility>

#include "server/foxglove_messages.h"

namespace needlepick::evaluation {

TrialRecording::TrialRecording(std::filesystem::path path, const server::TelemetryContext& context,
                               std::vector<std::array<Vector3, 4>> boards_R, std::uint64_t epoch_ns)
    : path_(std::move(path)),
      epoch_ns_(epoch_ns),
      builder_(context, std::move(boards_R), [this](Timestamp t) {
        return epoch_ns_ + static_cast<std::uint64_t>(std::max<std::int64_t>(t.count(), 0));
      }) {
  partial_path_ = path_;
  partial_path_ += ".partial";
}

Result<std::unique_ptr<TrialRecording>> TrialRecording::open(
    const std::filesystem::path& path, const server::TelemetryContext& context,
    std::vector<std::array<Vector3, 4>> boards_R, std::uint64_t epoch_ns) {
  std::unique_ptr<TrialRecording> r(
      new TrialRecording(path, context, std::move(boards_R), epoch_ns));
  if (Status s = r->writer_.open(r->partial_path_); !s) return s;
  for (const pipeline::RecordChannel& c : server::recorded_channels()) {
    const Result<std::uint16_t> schema =
        r->writer_.add_schema(c.schema_name, "jsonschema", c.schema);
    if (!schema) return schema.status();
    const Result<std::uint16_t> channel = r->writer_.add_channel(*schema, c.topic, "json");
    if (!channel) return channel.status();
    r->channel_ids_.push_back(*channel);
  }
  r->sequence_.assign(r->channel_ids_.size(), 0);
  return r;
}

TrialRecording::~TrialRecording() {
  if (closed_) return;
  (void)writer_.close();  // nothing to report from a destructor: the partial file goes
  std::error_code ec;
  std::filesystem::remove(partial_path_, ec);
}

void TrialRecording::write(int channel_id, std::uint64_t ns, const std::string& payload) {
  if (!error_.is_ok() || closed_) return;
  const auto index = static_cast<std::size_t>(channel_id - 1);
  if (index >= channel_ids_.size()) return;
  if (Status s = writer_.write_message(channel_ids_[index], sequence_[index]++, ns, ns, payload);
      !s) {
    error_ = s;
  }
}

void TrialRecording::tick(Timestamp now, const pipeline::RobotSnapshot& robot,
                          const pipeline::PerceivedSnapshot& perceived,
                          const pipeline::TaskSnapshot& task) {
  if (!pacer_.started()) pacer_.start(now);
  server::FoxgloveTick t;
  t.robot = &robot;
  t.perceived = &perceived;
  t.task = &task;
  t.now = now;
  builder_.begin(t);
  server::offer_due_channels(builder_, pacer_, now, [&](int id, const server::FoxgloveMessage& m) {
    write(id, m.ns, m.payload);
  });
  next_tick_ = now + from_seconds(server::FoxglovePacer::kPeriod_s);
}

void TrialRecording::log(Timestamp stamp, std::string_view level, const std::string& message) {
  const std::uint64_t ns = builder_.ns_of(stamp);
  write(server::kFoxgloveLogChannel, ns, server::foxglove_log(ns, level, message).dump());
}

Status TrialRecording::close() {
  if (closed_) return error_;
  closed_ = true;
  Status s = writer_.close();
  if (error_.is_ok() && !s.is_ok()) error_ = s;
  std::error_code ec;
  if (!error_.is_ok()) {
    std::filesystem::remove(partial_path_, ec);
    return error_;
  }
  std::filesystem::rename(partial_path_, path_, ec);
  if (ec) {
    error_ = Status(StatusCode::kUnavailable, "mcap: cannot rename '" + partial_path_.string() +
                                                  "' to '" + path_.string() + "': " + ec.message());
  }
  return error_;
}

}  // namespace needlepick::evaluation
