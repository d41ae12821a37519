#include "cli/options.hpp"

namespace rar::cli {

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::size_t pos = 0;
  while (pos <= s.size()) {
    std::size_t comma = s.find(',', pos);
    std::string tok = s.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
    while (!tok.empty() && tok.front() == ' ') tok.erase(0, 1);
    while (!tok.empty() && tok.back() == ' ') tok.pop_back();
    if (!tok.empty()) out.push_back(tok);
    if (comma == std::string::npos) break;
    pos = comma + 1;
  }
  return out;
}

void add_run_settings(CLI::App& cmd, RunSettings& s,
                      const std::function<bool(const RunSetting&)>& keep,
                      const std::function<void()>& after) {
  for (const RunSetting& e : run_settings_table()) {
    if (!keep(e)) continue;
    // Choices alone are in the type name already ({jpeg,png}).
    const std::string valid = e.choices && !e.non_empty ? "" : e.valid_text();
    const std::string help = e.help + (valid.empty() ? "" : "; valid: " + valid);
    if (e.type == SettingType::kBool) {
      bool* value = std::get<bool*>(e.ref(s));
      cmd.add_flag_function(
          e.flag(),
          [value, after](std::int64_t count) {
            *value = count > 0;
            if (after) after();
          },
          help);
      continue;
    }
    auto set = [&e, &s, after](const std::string& text) {
      try {
        set_run_setting(e, text, s);
      } catch (const SettingError& ex) {
        throw CLI::ValidationError(ex.what());
      }
      if (after) after();
    };
    std::string type = e.value_name;
    if (type.empty() && e.choices) {
      for (const std::string& c : e.choices()) type += (type.empty() ? "{" : ",") + c;
      type += "}";
    }
    if (type.empty()) {
      static const std::map<SettingType, std::string> names = {
          {SettingType::kInt, "INT"},         {SettingType::kReal, "FLOAT"},
          {SettingType::kText, "TEXT"},       {SettingType::kPath, "PATH"},
          {SettingType::kIntList, "INT,..."}, {SettingType::kTextList, "TEXT,..."},
          {SettingType::kShard, "i/n"}};
      type = names.at(e.type);
    }
    cmd.add_option_function<std::string>(e.flag(), set, help)
        ->type_name(type)
        ->default_str(run_setting_text(e, s));
  }
}

void add_endpoint_options(CLI::App& cmd, EndpointOptions& e) {
  // The table binds RunSettings; the endpoint part of one owned by the command is copied
  // to `e` as each flag is parsed.
  auto s = std::make_shared<RunSettings>();
  s->endpoint = e;
  add_run_settings(
      cmd, *s, [](const RunSetting& r) { return r.endpoint; },
      [s, &e] { e = s->endpoint; });  // keeps `s` alive with the options
}

}  // namespace rar::cli
