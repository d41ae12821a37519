// The page templates of templates/view/ and where they are found.
#include <cstdlib>
#include <system_error>

#include "rar/template.hpp"
#include "rar/util.hpp"
#include "rar/view.hpp"

namespace rar::view {

namespace fs = std::filesystem;

fs::path default_templates_dir() {
  if (const char* env = std::getenv("RAR_VIEW_TEMPLATES_DIR"); env && *env) return env;
  std::vector<fs::path> candidates;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    candidates.push_back(exe.parent_path() / "view");
    candidates.push_back(exe.parent_path().parent_path() / "share" / "rar-eval" / "view");
  }
  candidates.emplace_back(RAR_SOURCE_VIEW_TEMPLATES_DIR);
  for (const auto& dir : candidates)
    if (fs::is_regular_file(dir / "index.mustache", ec)) return dir;
  return candidates.back();
}

Templates Templates::load(const fs::path& dir) {
  Templates t;
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw DataError(dir.string() +
                    ": no such directory (the viewer's page templates; set "
                    "RAR_VIEW_TEMPLATES_DIR or install share/rar-eval/view)");
  for (const auto& entry : fs::directory_iterator(dir)) {
    const fs::path p = entry.path();
    const std::string ext = p.extension().string();
    if (ext == ".mustache")
      t.files_[p.stem().string()] = read_file(p);
    else if (ext == ".css" || ext == ".js")
      t.files_[p.filename().string()] = read_file(p);
  }
  for (const char* needed : {"head", "foot", "index", "run", "item", "compare", "graph", "tree",
                             "table", "view.css", "view.js"})
    if (!t.files_.count(needed))
      throw DataError((dir / needed).string() +
                      (std::string(needed).find('.') == std::string::npos ? ".mustache" : "") +
                      ": missing page template");
  return t;
}

std::string Templates::render(const std::string& name, const nlohmann::json& model) const {
  auto it = files_.find(name);
  if (it == files_.end()) throw std::invalid_argument("no page template '" + name + "'");
  return render_html_template(name + ".mustache", it->second, model, files_);
}

}  // namespace rar::view
