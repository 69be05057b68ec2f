#include <fitmat/batch/batch.h>
#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/export/identifier.h>
#include <fitmat/fit/fit_scan.h>
#include <fitmat/model/bsdf.h>
#include <fitmat/report/diagnosis_report.h>
#include <fitmat/report/fit_report.h>
#include <fitmat/report/html.h>
#include <fitmat/scan/dataset.h>
#include <fitmat_version.h>

#include <openssl/evp.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>

namespace fs = std::filesystem;

namespace fitmat::batch {

namespace {

constexpr const char *kFormat = "fitmat-batch/1";

double since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string read_text(const fs::path &file) {
    std::ifstream f(file, std::ios::binary);
    if (!f) fail(ErrorKind::io, file, "cannot open file");
    std::ostringstream s;
    s << f.rdbuf();
    return s.str();
}

nlohmann::json read_json(const fs::path &file) {
    std::ifstream f(file);
    if (!f) return nullptr;
    nlohmann::json j = nlohmann::json::parse(f, nullptr, false);
    return j.is_discarded() ? nlohmann::json() : j;
}

// OpenSSL's SHA-256 over a sequence of byte strings.
class Sha256 {
public:
    Sha256() : ctx_(EVP_MD_CTX_new(), EVP_MD_CTX_free) {
        if (!ctx_ || EVP_DigestInit_ex(ctx_.get(), EVP_sha256(), nullptr) != 1) throw Error(ErrorKind::internal, "SHA-256 unavailable");
    }
    void add(const std::string &bytes) {
        // Length-prefixed, so that ("ab", "c") and ("a", "bc") differ.
        std::string n = std::to_string(bytes.size()) + ":";
        EVP_DigestUpdate(ctx_.get(), n.data(), n.size());
        EVP_DigestUpdate(ctx_.get(), bytes.data(), bytes.size());
    }
    std::string hex() {
        unsigned char d[EVP_MAX_MD_SIZE];
        unsigned int len = 0;
        EVP_DigestFinal_ex(ctx_.get(), d, &len);
        static const char *digits = "0123456789abcdef";
        std::string s;
        for (unsigned i = 0; i < len; ++i) (s += digits[d[i] >> 4]) += digits[d[i] & 15];
        return s;
    }

private:
    std::unique_ptr<EVP_MD_CTX, void (*)(EVP_MD_CTX *)> ctx_;
};

// Thrown from a progress point once the batch is asked to stop.
struct Interrupted {};

void write_file(const fs::path &file, const std::string &text) {
    std::ofstream f(file, std::ios::binary);
    f << text;
    if (!f) fail(ErrorKind::io, file, "write failed");
}

// Temporaries a hard kill (SIGKILL, power loss) left beside a material folder.
void remove_stale_temporaries(const fs::path &out_root, const std::string &name) {
    std::error_code ec;
    const std::string prefix = "." + name + ".tmp-";
    for (fs::directory_iterator it(out_root, ec), end; !ec && it != end; it.increment(ec))
        if (it->path().filename().string().rfind(prefix, 0) == 0) fs::remove_all(it->path(), ec);
}

std::string csv_field(const std::string &s) {
    if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
    std::string o = "\"";
    for (char c : s) o += c == '"' ? std::string("\"\"") : std::string(1, c);
    return o + "\"";
}

std::string number(const nlohmann::json &j, const char *key, const char *f = "%.6g") {
    if (!j.is_object() || !j.contains(key) || !j[key].is_number()) return "";
    return report::fmt(double(j[key]), f);
}

// "effect(param=value, ...)" for each finding.
std::string findings_text(const nlohmann::json &findings) {
    std::string s;
    for (const auto &f : findings) {
        if (!s.empty()) s += "; ";
        s += (f.is_object() && f.contains("effect") && f["effect"].is_string() ? f["effect"].get<std::string>() : std::string("?")) + "(";
        bool first = true;
        if (!f.is_object() || !f.contains("parameters") || !f["parameters"].is_object()) {
            s += ")";
            continue;
        }
        for (const auto &[k, v] : f["parameters"].items()) {
            if (!v.is_number()) continue;
            s += (first ? "" : ", ") + k + "=" + report::fmt(double(v), "%.4g");
            first = false;
        }
        s += ")";
    }
    return s;
}

} // namespace

const char *status_name(Status s) {
    switch (s) {
    case Status::fitted: return "fitted";
    case Status::skipped: return "skipped";
    case Status::failed: return "failed";
    case Status::interrupted: return "interrupted";
    }
    return "?";
}

nlohmann::json outcome_json(const Outcome &o) {
    return {{"name", o.item.name}, {"dataset", o.item.dataset.string()}, {"status", status_name(o.status)}, {"error", o.error},
            {"seconds", o.seconds}};
}

Outcome outcome_from_json(const nlohmann::json &j) {
    auto text = [&](const char *key) {
        if (!j.is_object() || !j.contains(key) || !j[key].is_string())
            throw Error(ErrorKind::bad_input, std::string("batch outcome: '") + key + "' must be a string");
        return j[key].get<std::string>();
    };
    Outcome o;
    o.item = {text("name"), text("dataset")};
    if (file_stem(o.item.name) != o.item.name) throw Error(ErrorKind::bad_input, "batch outcome: name '" + o.item.name + "' is not a safe folder name");
    const std::string s = text("status");
    const Status all[] = {Status::fitted, Status::skipped, Status::failed, Status::interrupted};
    auto it = std::find_if(std::begin(all), std::end(all), [&](Status x) { return s == status_name(x); });
    if (it == std::end(all)) throw Error(ErrorKind::bad_input, "batch outcome: unknown status '" + s + "'");
    o.status = *it;
    o.error = j.contains("error") ? text("error") : "";
    if (j.contains("seconds") && !j["seconds"].is_number()) throw Error(ErrorKind::bad_input, "batch outcome: 'seconds' must be a number");
    o.seconds = j.value("seconds", 0.0);
    return o;
}

nlohmann::json options_json(const Options &o) {
    const FitOptions &f = o.fit;
    return {{"grid", f.grid},          {"encoding", encoding_name(f.encoding)}, {"optimizer", f.optimizer},
            {"glossy", f.glossy},      {"classic_diffuse", f.classic_diffuse},  {"values", f.values},
            {"roughnesses", f.roughnesses}, {"starts", f.starts},               {"optimizer_share", f.optimizer_share},
            {"folds", f.folds},        {"compare_encodings", f.compare_encodings}, {"smoothing_deg", f.smoothing_deg},
            {"diagnose", o.diagnose},          {"correct", o.diagnose && o.correct},
            {"base", f.base == BaseMode::physical ? "physical" : "single"}};
}

std::vector<Item> plan(const std::vector<fs::path> &datasets) {
    if (datasets.empty()) throw Error(ErrorKind::bad_input, "batch: no datasets given");
    std::vector<Item> items;
    std::map<std::string, int> seen;
    for (const auto &d : datasets) {
        fs::path p = d.filename().empty() ? d.parent_path() : d;
        std::string base = file_stem(p.filename().string());
        // Names are compared as the file system on a case-insensitive volume would.
        std::string key = base;
        std::transform(key.begin(), key.end(), key.begin(), [](unsigned char c) { return char(std::tolower(c)); });
        int n = ++seen[key];
        items.push_back({n == 1 ? base : base + "_" + std::to_string(n), d});
    }
    return items;
}

std::string input_hash(const fs::path &dataset, const nlohmann::json &options) {
    std::error_code ec;
    if (!fs::is_directory(dataset, ec)) fail_input(dataset, "not a folder (a fitmat-scan/1 dataset is a folder)");
    std::vector<fs::path> files;
    for (fs::recursive_directory_iterator it(dataset, ec), end; !ec && it != end; it.increment(ec))
        if (it->is_regular_file(ec)) files.push_back(fs::relative(it->path(), dataset));
    if (ec) fail(ErrorKind::io, dataset, "cannot list: " + ec.message());
    std::sort(files.begin(), files.end());
    Sha256 h;
    h.add(FITMAT_VERSION_STRING);
    h.add(options.dump());
    for (const auto &f : files) {
        h.add(f.generic_string());
        h.add(read_text(dataset / f));
    }
    return h.hex();
}

Outcome fit_one(const Item &item, const fs::path &out_root, const Options &o, Engine &engine, const Progress &progress,
                const std::atomic<bool> *cancel) {
    Outcome r{item, Status::failed, "", 0};
    const auto t0 = std::chrono::steady_clock::now();
    const fs::path folder = out_root / item.name;
    auto say = [&](const std::string &stage, double share) {
        if (cancel && cancel->load()) throw Interrupted{};
        if (progress) progress(stage, share);
    };
    try {
        const nlohmann::json options = options_json(o);
        say("hashing", 0);
        const std::string hash = input_hash(item.dataset, options);
        nlohmann::json done = read_json(folder / "batch.json");
        // A record that is not this one's (another format, another hash, or not readable as
        // one) means fit again.
        if (done.is_object() && done.contains("format") && done["format"] == kFormat && done.contains("input_hash") &&
            done["input_hash"] == hash) {
            r.status = Status::skipped;
            return r;
        }
        remove_stale_temporaries(out_root, item.name);
        Dataset d = read_dataset(item.dataset);
        // The diagnosis first: its sensor and geometry findings correct the fit.
        FittedScan run = fit_scan(d, o.fit, o.diagnose, o.correct, engine, [&](const std::string &s, double x) {
            say(s.rfind("diagnose: ", 0) == 0 ? s : "fit: " + s, x);
        });
        diagnose::ForFit &dg = run.diagnosis;
        FitResult &fit = run.fit;
        say("writing", 1);
        nlohmann::json record = {{"format", kFormat},
                                 {"fitmat", FITMAT_VERSION_STRING},
                                 {"dataset", fs::absolute(item.dataset).lexically_normal().string()},
                                 {"input_hash", hash},
                                 {"options", options},
                                 {"warnings", d.warnings},
                                 {"seconds", since(t0)}};
        report::write_fit_folder(folder, fit, o.diagnose ? &dg : nullptr, [&](const fs::path &dir) {
            report::write_fit_thumbnail(dir / "thumbnail.png", fit);
            write_file(dir / "batch.json", record.dump(1) + "\n");   // last: the folder is whole
        });
        r.status = Status::fitted;
    } catch (const Interrupted &) {
        r.status = Status::interrupted;
        r.error = "interrupted before it finished; nothing was written";
    } catch (const Error &e) {
        r.error = e.what();
    } catch (const std::bad_alloc &) {
        r.error = "out of memory";
    } catch (const std::exception &e) {
        r.error = std::string("internal error: ") + e.what();
    }
    // An optimizer's C core may turn the stop into its own exception.
    if (cancel && cancel->load() && r.status == Status::failed) {
        r.status = Status::interrupted;
        r.error = "interrupted before it finished; nothing was written";
    }
    r.seconds = since(t0);
    return r;
}

namespace {

// The index row of a material folder; throws nlohmann's exceptions on files of another shape.
nlohmann::json summary_of(const fs::path &folder) {
    nlohmann::json rec = read_json(folder / "batch.json");
    nlohmann::json fit = read_json(folder / "fit.json");
    if (!rec.is_object() || !fit.is_object()) return nullptr;
    nlohmann::json s = {{"material", fit.value("material", "")},
                        {"family", fit["base"].value("family", "")},
                        {"value", fit["base"]["value"]},
                        {"roughness", fit["base"]["roughness"]},
                        {"grid", fit["grid"]},
                        {"encoding", fit.value("encoding", "")},
                        {"in_sample_mre", fit["metrics"]["in_sample"]["mre"]},
                        {"in_sample_rmse_w", fit["metrics"]["in_sample"]["rmse_w"]},
                        {"held_out_mre", nullptr},
                        {"held_out_rmse_w", nullptr},
                        {"findings", nullptr},
                        {"seconds", rec["seconds"]}};
    if (fit["held_out"].is_object()) {
        s["held_out_mre"] = fit["held_out"]["unsmoothed_mre"];
        s["held_out_rmse_w"] = fit["held_out"]["unsmoothed_rmse_w"];
    }
    nlohmann::json dg = read_json(folder / "diagnosis.json");
    if (dg.is_object()) s["findings"] = dg["findings"];
    return s;
}

} // namespace

nlohmann::json summarize(const fs::path &folder) {
    try {
        return summary_of(folder);
    } catch (const nlohmann::json::exception &) {
        return nullptr;   // files of another shape than fitmat writes: no complete material
    }
}

void write_index(const fs::path &out_root, const std::vector<Outcome> &outcomes) {
    using report::fmt;
    using report::html;
    std::ostringstream csv, h;
    csv << "name,status,material,family,value,roughness,grid,encoding,in_sample_mre,in_sample_rmse_w,held_out_mre,held_out_rmse_w,"
           "findings,error\n";
    int ok = 0, failed = 0;
    for (const auto &o : outcomes) (o.status == Status::fitted || o.status == Status::skipped ? ok : failed)++;
    h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>fitmat batch</title>\n"
         "<style>body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse}"
         "td,th{border:1px solid #ccc;padding:3px 8px;vertical-align:middle}th{background:#f3f3f3}"
         "td.n{text-align:right}tr.failed td{background:#fdecea}img{display:block}</style></head><body>\n"
      << "<h1>fitmat batch</h1>\n<p>" << outcomes.size() << " datasets: " << ok << " materials, " << failed
      << " failed or not finished. The same numbers are in <a href=\"summary.csv\">summary.csv</a>.</p>\n"
      << "<table id=\"materials\"><tr><th>curves</th><th>name</th><th>base</th><th>value</th><th>roughness</th>"
         "<th>in-sample MRE</th><th>held-out MRE</th><th>diagnosis</th><th>status</th></tr>\n";
    for (const auto &o : outcomes) {
        const std::string &name = o.item.name;
        nlohmann::json s = o.status == Status::fitted || o.status == Status::skipped ? summarize(out_root / name) : nlohmann::json();
        const bool have = s.is_object();
        std::string findings = have && s["findings"].is_array() ? findings_text(s["findings"]) : "";
        csv << csv_field(name) << "," << status_name(o.status) << ",";
        if (have)
            csv << csv_field(s["material"]) << "," << s["family"].get<std::string>() << "," << number(s, "value") << ","
                << number(s, "roughness") << "," << s["grid"] << "," << s["encoding"].get<std::string>() << "," << number(s, "in_sample_mre")
                << "," << number(s, "in_sample_rmse_w") << "," << number(s, "held_out_mre") << "," << number(s, "held_out_rmse_w")
                << "," << csv_field(s["findings"].is_array() ? (findings.empty() ? "none" : findings) : "not run") << ",";
        else
            csv << ",,,,,,,,,,,";
        csv << csv_field(have ? "" : o.error) << "\n";

        const std::string id = file_stem(name);
        h << "<tr id=\"row-" << html(id) << "\" data-name=\"" << html(name) << "\"" << (have ? "" : " class=\"failed\"") << ">";
        if (!have) {
            h << "<td></td><td>" << html(name) << "</td><td colspan=\"6\" class=\"error\">" << html(o.error) << "</td><td class=\"status\">"
              << status_name(o.status) << "</td></tr>\n";
            continue;
        }
        const std::string link = html(name) + "/report.html";
        h << "<td><a href=\"" << link << "\"><img src=\"" << html(name) << "/thumbnail.png\" alt=\"curves of " << html(name)
          << "\" width=\"240\" height=\"150\"></a></td><td><a href=\"" << link << "\">" << html(name) << "</a></td><td>"
          << html(s["family"].get<std::string>()) << "</td><td class=\"n value\">" << fmt(s["value"]) << "</td><td class=\"n roughness\">"
          << fmt(s["roughness"]) << "</td><td class=\"n in_sample_mre\">" << fmt(100 * double(s["in_sample_mre"]), "%.2f%%")
          << "</td><td class=\"n held_out_mre\">"
          << (s["held_out_mre"].is_number() ? fmt(100 * double(s["held_out_mre"]), "%.2f%%") : std::string("not run")) << "</td><td class=\"findings\">";
        if (!s["findings"].is_array()) h << "not run";
        else if (findings.empty()) h << "none";
        else h << "<a href=\"" << html(name) << "/diagnosis/report.html\">" << html(findings) << "</a>";
        h << "</td><td class=\"status\">" << status_name(o.status) << "</td></tr>\n";
    }
    h << "</table>\n<p>In-sample MRE is that of the grids the factors were built from; held-out MRE that of steps left out "
         "of the factors (k-fold over steps). The diagnosis names what the physical model needed beyond its baseline.</p>\n"
         "</body></html>\n";
    std::error_code ec;
    fs::create_directories(out_root, ec);
    if (ec) fail(ErrorKind::io, out_root, "cannot create folder: " + ec.message());
    write_file_atomically(out_root / "summary.csv", csv.str());
    write_file_atomically(out_root / "index.html", h.str());
}

} // namespace fitmat::batch
