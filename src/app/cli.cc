#include "app/cli.h"

#include "app/data_paths.h"
#include "core/config.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <iostream>
#include <stdexcept>
#include <string>

namespace needlepick::app {
namespace {

bool contains(const std::vector<std::string>& v, const std::string& s) {
  return std::find(v.begin(), v.end(), s) != v.end();
}

void print_json(const nlohmann::json& j) { std::cout << j.dump() << std::endl; }

int print_error(const std::string& code, const std::string& message, int exit_code) {
  print_json({{"error", {{"code", code}, {"message", message}}}});
  return exit_code;
}

std::string trim(const std::string& s) {
  const auto first = s.find_first_not_of(" \t");
  if (first == std::string::npos) return "";
  const auto last = s.find_last_not_of(" \t");
  return s.substr(first, last - first + 1);
}

}  // namespace

CliError usage_error(const std::string& message) { return CliError("usage", message, 2); }

CliError status_error(const Status& status) {
  return CliError(std::string(status_slug(status.code())), status.message(), 1);
}

Arguments::Arguments(const std::vector<std::string>& args, const std::vector<std::string>& options,
                     const std::vector<std::string>& flags) {
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a.rfind("--", 0) != 0) throw usage_error("unexpected argument '" + a + "'");
    std::string name = a.substr(2);
    std::optional<std::string> inline_value;
    if (const auto eq = name.find('='); eq != std::string::npos) {
      inline_value = name.substr(eq + 1);
      name = name.substr(0, eq);
    }
    if (values_.count(name) != 0) throw usage_error("--" + name + " given more than once");
    if (contains(flags, name)) {
      if (inline_value) throw usage_error("--" + name + " takes no value");
      values_[name] = "";
    } else if (contains(options, name)) {
      if (inline_value) {
        values_[name] = *inline_value;
      } else {
        if (i + 1 >= args.size()) throw usage_error("--" + name + " needs a value");
        values_[name] = args[++i];
      }
    } else {
      throw usage_error("unknown option --" + name);
    }
  }
}

bool Arguments::has(const std::string& name) const { return values_.count(name) != 0; }

std::string Arguments::required(const std::string& name) const {
  const auto it = values_.find(name);
  if (it == values_.end()) throw usage_error("missing required option --" + name);
  return it->second;
}

std::optional<std::string> Arguments::optional(const std::string& name) const {
  const auto it = values_.find(name);
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

std::vector<double> parse_number_list(const std::string& text, const std::string& what) {
  std::vector<double> out;
  std::size_t start = 0;
  while (true) {
    const std::size_t comma = text.find(',', start);
    const std::string item =
        trim(text.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    double v = 0.0;
    const auto [ptr, ec] = std::from_chars(item.data(), item.data() + item.size(), v);
    if (item.empty() || ec != std::errc() || ptr != item.data() + item.size()) {
      throw usage_error(what + ": '" + item + "' (item " + std::to_string(out.size() + 1) +
                        ") is not a number");
    }
    if (!std::isfinite(v)) {
      throw usage_error(what + ": item " + std::to_string(out.size() + 1) + " is not finite");
    }
    out.push_back(v);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

cv::Size parse_resolution(const std::string& text, const std::string& what) {
  const auto x = text.find('x');
  int w = 0, h = 0;
  try {
    if (x == std::string::npos) throw std::invalid_argument("no x");
    std::size_t used_w = 0, used_h = 0;
    w = std::stoi(text.substr(0, x), &used_w);
    h = std::stoi(text.substr(x + 1), &used_h);
    if (used_w != x || used_h != text.size() - x - 1) throw std::invalid_argument("junk");
  } catch (const std::exception&) {
    throw usage_error(what + " must be WIDTHxHEIGHT in pixels, e.g. 640x480, got '" + text + "'");
  }
  return {w, h};
}

std::vector<double> Arguments::numbers(const std::string& name, std::size_t count) const {
  const std::vector<double> v = parse_number_list(required(name), "--" + name);
  if (count != 0 && v.size() != count) {
    throw usage_error("--" + name + " needs " + std::to_string(count) +
                      " comma-separated numbers, got " + std::to_string(v.size()));
  }
  return v;
}

long long Arguments::integer(const std::string& name, long long fallback, long long min,
                             long long max) const {
  const auto text = optional(name);
  if (!text) return fallback;
  long long v = 0;
  const auto [ptr, ec] = std::from_chars(text->data(), text->data() + text->size(), v);
  if (text->empty() || ec != std::errc() || ptr != text->data() + text->size()) {
    throw usage_error("--" + name + ": '" + *text + "' is not an integer");
  }
  if (v < min || v > max) {
    throw usage_error("--" + name + ": " + *text + " is outside [" + std::to_string(min) + ", " +
                      std::to_string(max) + "]");
  }
  return v;
}

int dispatch(const std::vector<Subcommand>& commands, const std::vector<std::string>& args) {
  auto help_for = [&](const std::string& prefix) {
    nlohmann::json list = nlohmann::json::array();
    for (const Subcommand& c : commands) {
      if (c.path.rfind(prefix, 0) == 0) {
        list.push_back(
            {{"command", "needlepick " + c.path}, {"usage", c.usage}, {"summary", c.summary}});
      }
    }
    return list;
  };
  const bool wants_help = std::any_of(
      args.begin(), args.end(), [](const std::string& a) { return a == "--help" || a == "-h"; });

  // Longest command path that matches the leading words.
  const Subcommand* match = nullptr;
  std::size_t match_words = 0;
  for (const Subcommand& c : commands) {
    std::vector<std::string> words;
    std::size_t s = 0;
    while (s <= c.path.size()) {
      const std::size_t sp = c.path.find(' ', s);
      words.push_back(c.path.substr(s, sp == std::string::npos ? std::string::npos : sp - s));
      if (sp == std::string::npos) break;
      s = sp + 1;
    }
    if (words.size() <= args.size() && std::equal(words.begin(), words.end(), args.begin()) &&
        words.size() > match_words) {
      match = &c;
      match_words = words.size();
    }
  }

  if (match == nullptr) {
    std::string prefix;
    for (const std::string& a : args) {
      if (a.rfind("-", 0) == 0) break;
      prefix += (prefix.empty() ? "" : " ") + a;
    }
    nlohmann::json list = help_for(prefix);
    if (wants_help || args.empty()) {
      if (list.empty()) list = help_for("");
      print_json({{"help", {{"commands", list}}}});
      return args.empty() ? 2 : 0;
    }
    if (!list.empty()) {
      return print_error("usage", "'" + prefix + "' needs a subcommand: see --help", 2);
    }
    return print_error("usage", "unknown command '" + prefix + "': see needlepick --help", 2);
  }
  if (wants_help) {
    print_json({{"help",
                 {{"command", "needlepick " + match->path},
                  {"usage", match->usage},
                  {"summary", match->summary}}}});
    return 0;
  }
  try {
    const std::vector<std::string> rest(args.begin() + static_cast<long>(match_words), args.end());
    const nlohmann::json out = match->handler(rest);
    // A long-running command (run) prints its line itself once serving and returns discarded.
    if (!out.is_discarded()) print_json(out);
    return 0;
  } catch (const CliError& e) {
    return print_error(e.code(), e.what(), e.exit_code());
  } catch (const ConfigError& e) {
    // The file and the field (a JSON pointer; "" for the whole file) also as members, so that
    // scripts need not parse the message.
    print_json(
        {{"error",
          {{"code", "config"}, {"message", e.what()}, {"file", e.file()}, {"field", e.field()}}}});
    return 1;
  } catch (const DataDirError& e) {
    return print_error("data_dir", e.what(), 1);
  } catch (const std::exception& e) {
    return print_error("internal", e.what(), 1);
  }
}

}  // namespace needlepick::app
