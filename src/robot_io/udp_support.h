// What every UDP endpoint of the sawSocketStreamer protocol shares: Boost.Asio's UDP headers and
// the one place socket errors become a Status (Beast-examples style `fail(ec, what)`). Used by
// the dvrk backend and by firmware_sim's streamer emulation.
#pragma once

#include <string>
#include <string_view>

// g++ 12 reports "potential null pointer dereference" inside Boost.Asio's scheduler after
// inlining (a false positive, GCC bug 105580 family); the warning is attributed to the header's
// lines, so silencing it for the includes alone keeps it active for our code.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wnull-dereference"
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/udp.hpp>
#pragma GCC diagnostic pop

#include "core/status.h"

namespace needlepick::udp_support {

namespace asio = boost::asio;
using udp = asio::ip::udp;

/// A socket error as a Status naming what was being done.
inline Status fail(const boost::system::error_code& ec, std::string_view what) {
  return Status{StatusCode::kUnavailable, std::string(what) + ": " + ec.message()};
}

/// True for the errors a non-blocking socket returns when nothing is pending.
inline bool is_would_block(const boost::system::error_code& ec) {
  return ec == asio::error::would_block || ec == asio::error::try_again;
}

}  // namespace needlepick::udp_support
