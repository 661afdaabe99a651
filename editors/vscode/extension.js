// Starts `khc lsp` (or the command in the khc.server.command setting) for .kh files.
const vscode = require("vscode");
const { LanguageClient, TransportKind } = require("vscode-languageclient/node");

let client;

function activate(context) {
  const [command, ...args] = vscode.workspace
    .getConfiguration("khc")
    .get("server.command", ["khc", "lsp"]);
  const server = { command, args, transport: TransportKind.stdio };
  client = new LanguageClient(
    "khc",
    "khc language server",
    { run: server, debug: server },
    { documentSelector: [{ scheme: "file", language: "kh" }] }
  );
  context.subscriptions.push({ dispose: () => client && client.stop() });
  return client.start();
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate };
